"""Agents that see the road: the simulator's affordances, the perception network that reads them from the
frame, the observation the agent gets (a function of the frame and the speed only), and the competence rule
that counts driving."""

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from uarl import config, pipeline
from uarl.rl import competence
from uarl.scenario import affordances as A


def _env(map_name="track", seed=3):
    from uarl.scenario.sim import make_env

    env = make_env(map_name, 64)
    env.reset(seed=seed)
    return env


def test_the_affordances_agree_with_the_simulator_they_are_read_from():
    from uarl.scenario.expert import IDMExpert

    for m in ("track", "oval", "large"):
        env = _env(m)
        expert, checked = IDMExpert(), 0
        for _ in range(40):
            _, _, term, trunc, info = env.step(expert(env))
            if term or trunc:
                break
            r, v = A.raw(env), A.affordances(env)
            assert v.shape == (len(A.NAMES),) and v.dtype == np.float32 and np.all(np.isfinite(v))
            np.testing.assert_allclose(A.to_si(v), [r[n] for n in A.NAMES], rtol=1e-5, atol=1e-4)
            assert r["lateral_offset"] == pytest.approx(info["lateral_offset"], abs=1e-9)
            lanes = len(env.unwrapped.road.network.graph[env.unwrapped.vehicle.lane_index[0]][env.unwrapped.vehicle.lane_index[1]])
            assert r["room_left"] + r["room_right"] == pytest.approx(lanes * env.unwrapped.vehicle.lane.width_at(0), rel=0.05)
            assert r["gap"] == pytest.approx(min(info["gap"], A.GAP_CLIP))
            assert r["room_left"] > 0 and r["room_right"] > 0  # the expert stays on the road
            checked += 1
        assert checked >= 10


def test_the_heading_ahead_reads_the_curve_coming_up():
    """Where the lane 30 m ahead has turned, it has turned further than 5 m ahead (the lane keeps bending the
    same way; both are relative to the ego's heading, so its heading error cancels in the difference)."""
    env = _env("oval", seed=0)
    from uarl.scenario.expert import IDMExpert

    expert, seen = IDMExpert(), []
    for _ in range(150):
        env.step(expert(env))
        r = A.raw(env)
        seen.append((r["heading_5"], r["heading_30"]))
    h5, h30 = np.array(seen).T
    bend = np.abs(h30) > 0.3
    assert bend.any(), "the oval's bends must show up within 150 steps"
    assert np.mean(np.sign(h30[bend] - h5[bend]) == np.sign(h30[bend])) > 0.9


class _Probe:
    """A perception encoder that records what it was given."""

    dim = len(A.NAMES)

    def __init__(self):
        self.calls = []

    def __call__(self, images, speed):
        self.calls.append((images.copy(), np.asarray(speed).copy()))
        return np.tile(images.reshape(len(images), -1).mean(1, keepdims=True) / 255.0, (1, self.dim)).astype(np.float32) \
            + np.asarray(speed, np.float32).reshape(-1, 1)


def _venv(encoder_name, n=2):
    from uarl.rl.reward import RewardCoefficients

    study = config.validate({"algo": {"encoder": encoder_name}, "run": {"duration": 3.0, "seeds": [0], "n_envs": n},
                             "conditions": [{"name": "baseline"}]})
    spec = SimpleNamespace(study=study, seed=0, env_maps=["track", "oval"][:n], condition=study.conditions[0],
                           coefficients=lambda: RewardCoefficients(l_task=1.0, l_coll=0.1, l_risk=0.0),
                           input_dirs={})
    return study, spec


def test_the_perception_agent_observes_a_function_of_the_frame_and_speed_only():
    """Every observation (the terminal ones too) is the encoder's output on that step's frame and speed, the
    observation holds nothing else, and the simulator's affordances never reach it."""
    from uarl.rl.train import make_vec_env

    _, spec = _venv("perception")
    probe = _Probe()
    venv = make_vec_env(spec, probe)
    assert set(venv.observation_space.spaces) == {"affordances", "speed"}
    obs = venv.reset()
    assert set(obs) == {"affordances", "speed"}
    ends = 0
    for _ in range(30):
        venv.step_async(np.tile([[1.0, 1.0]], (2, 1)))  # full throttle, full lock: the episodes end soon
        obs, _, dones, infos = venv.step_wait()
        images, speeds = probe.calls[-1]
        np.testing.assert_array_equal(obs["affordances"], probe(images[:2], speeds[:2]))
        for i in np.flatnonzero(~np.asarray(dones)):  # the recordings' frame: the one the agent saw
            np.testing.assert_array_equal(infos[i]["camera"], images[i])
        for j, i in enumerate(k for k, d in enumerate(dones) if d):
            ends += 1
            term = infos[i]["terminal_observation"]
            np.testing.assert_array_equal(infos[i]["camera"], images[2 + j])  # a finished episode's: its last frame
            assert set(term) == {"affordances", "speed"}
            np.testing.assert_array_equal(term["affordances"], probe(images[2 + j][None], speeds[2 + j][None])[0])
    assert ends >= 1
    assert not any(hasattr(e, "observation") and "Affordances" in type(e).__name__ for e in venv.venv.venv.envs)


def test_the_privileged_reference_observes_the_simulators_affordances():
    from uarl.rl.train import make_vec_env

    _, spec = _venv("privileged", n=2)
    venv = make_vec_env(spec, None)
    obs = venv.reset()
    for _ in range(3):
        venv.step_async(np.zeros((2, 2)))
        obs, _, dones, _ = venv.step_wait()
    for i, e in enumerate(venv.venv.venv.envs):
        if not dones[i]:
            np.testing.assert_array_equal(obs["affordances"][i], A.affordances(e))


def test_success_counts_driving_not_parking():
    ep = pd.DataFrame([
        {"termination": "time", "distance": 4.5},          # parked until the time limit
        {"termination": "time", "distance": 160.0},        # slow, but drove
        {"termination": "distance", "distance": 300.0},
        {"termination": "collision", "distance": 250.0},
        {"termination": "off_road", "distance": 200.0},
    ])
    assert competence.success(ep).tolist() == [False, True, True, False, False]
    rows = ep.assign(policy="p", map="track", limit=ep["termination"].isin(["time", "distance"]), off_road=ep["termination"] == "off_road",
                     collision=ep["termination"] == "collision", mean_speed=5.0, cost=0.0)
    t = competence.summarise(rows)
    assert t.loc[0, "success_rate"] == pytest.approx(0.4) and t.loc[0, "limit_rate"] == pytest.approx(0.6)
    assert [c for c in competence.TABLE_COLUMNS if c not in ("policy", "map")] == list(t.columns[2:])


def test_the_goal_by_rule_version():
    t = pd.DataFrame({"map": ["track", "oval", "large"], "success_rate": [0.9, 0.8, 0.5], "limit_rate": [1.0, 1.0, 1.0],
                      "off_road_rate": [0.0, 0.1, 0.0]})
    assert competence.goal(t, ["track", "oval"], "large", rule=2)["meets_goal"]
    assert competence.goal(t.assign(success_rate=[0.9, 0.7, 0.9]), ["track", "oval"], "large", rule=2)["meets_goal"] is False
    assert competence.goal(t.assign(success_rate=0.0), ["track", "oval"], "large", rule=1)["meets_goal"]  # version 1: limits
    with pytest.raises(ValueError, match="allowed RULE.md versions"):
        competence.goal(t, ["track", "oval"], "large", rule=4)
    # version 3 tunes the constrained agent's gains and reports competence as version 2 does
    assert competence.goal(t, ["track", "oval"], "large", rule=3) == competence.goal(t, ["track", "oval"], "large", rule=2)


def test_the_privileged_reference_never_wins_a_round():
    from uarl.procedures import tuning

    table = pd.DataFrame([
        {"round": "r", "config": "privileged_ddpg", "encoder": "privileged", "algo": "ddpg", "seeds": 3, "score": 0.9,
         "cpu_ms_per_transition": 5.0},
        {"round": "r", "config": "perception_ddpg", "encoder": "perception", "algo": "ddpg", "seeds": 3, "score": 0.5,
         "cpu_ms_per_transition": 5.0},
    ])
    assert tuning.winner(table, "r")["config"] == "perception_ddpg"


def test_the_perception_artifact_names_what_determines_it(tmp_path):
    P = SimpleNamespace(root=tmp_path, profile="t", require_clean=False)
    key = lambda **p: pipeline.perception(config.validate({"perception": p}), P).key  # noqa: E731
    assert key() == key(workers=3, threads=1, device="cpu")  # where and how fast: not what
    assert len({key(), key(epochs=3), key(noise=[0.0, 0.2]), key(rho=0.5), key(episodes_per_map=5)}) == 5
    assert pipeline.perception(config.validate({"seed": 1}), P).key != key()


def test_the_perception_network_trains_and_scores_every_affordance(tmp_path):
    """Rollouts -> network -> metrics at tiny scale; the network then reads a frame as the agent's encoder."""
    from uarl.perception import model
    from uarl.perception.data import Rollouts, collect

    study = config.validate({"perception": {"episodes_per_map": 2, "heldout_episodes": 1, "duration": 4.0, "epochs": 2,
                                            "workers": 1, "noise": [0.0, 0.3]}, "run": {"seeds": [0]}})
    data, summaries = collect(Rollouts.of(study), progress=False)
    assert {s["sigma"] for s in summaries} == {0.0, 0.3} and set(data["map"]) == {"track", "oval", "large"}
    again, _ = collect(Rollouts.of(study), progress=False)  # the data are a function of the parameters
    np.testing.assert_array_equal(again["labels"], data["labels"])
    np.testing.assert_array_equal(again["images"], data["images"])
    model.build(study, tmp_path, progress=False)
    met = pd.read_csv(tmp_path / model.METRICS)
    assert list(met["affordance"]) == list(A.NAMES) and {"val", "heldout"} <= set(met.columns)
    enc = model.PerceptionEncoder(tmp_path, device="cpu")
    out = enc(data["images"][:3], data["speed"][:3, None])
    assert out.shape == (3, len(A.NAMES)) and np.all(np.isfinite(out))
    np.testing.assert_allclose(out, model.predict(enc.model, data["images"][:3], data["speed"][:3]), rtol=1e-5, atol=1e-6)


def test_the_history_holds_the_last_vectors_in_training_and_in_evaluation():
    """algo.history 3: the observation is the last 3 affordance vectors, oldest first, the episode's first one
    standing in for those before it; the evaluation policy builds the same from the same vectors."""
    from uarl.rl.train import make_vec_env

    study, spec = _venv("privileged")
    spec.study = study.model_copy(update={"algo": study.algo.model_copy(update={"history": 3})})
    venv = make_vec_env(spec, None)
    obs = venv.reset()
    first = obs["affordances"].reshape(2, 3, -1)
    assert (first == first[:, :1]).all()
    seen = [first[:, -1]]
    for _ in range(6):
        venv.step_async(np.zeros((2, 2)))
        obs, _, dones, infos = venv.step_wait()
        h = obs["affordances"].reshape(2, 3, -1)
        for i, e in enumerate(venv.venv.venv.venv.envs):
            if not dones[i]:
                np.testing.assert_array_equal(h[i, -1], A.affordances(e))
                np.testing.assert_array_equal(h[i, -2], seen[-1][i])
        seen.append(h[:, -1])
    recorded = []

    class Model:
        def predict(self, o, deterministic):
            recorded.append(o["affordances"].copy())
            return np.zeros(2, np.float32), None

    policy = competence.AgentPolicy(Model(), "p", view="privileged", history=3)
    env = _env("track", seed=1)
    policy.reset(1)
    v0 = A.affordances(env)
    policy({"speed": np.array([5.0], np.float32), "image": None}, env)
    env.step(np.zeros(2))
    v1 = A.affordances(env)
    policy({"speed": np.array([5.0], np.float32), "image": None}, env)
    np.testing.assert_array_equal(recorded[0], np.concatenate([v0, v0, v0]))
    np.testing.assert_array_equal(recorded[1], np.concatenate([v0, v0, v1]))


def test_history_is_an_option_of_the_affordance_encoders_only():
    with pytest.raises(config.ConfigError, match="history=2 is an option of the encoders perception and privileged"):
        config.validate({"algo": {"history": 2}})
    assert "history" not in pipeline.rl_run_params(config.validate({}), config.validate({}).conditions[0], 0)["ddpg"]


def test_the_final_actor_travels_with_the_record_and_acts_as_the_final_model(tmp_path):
    """A run on affordances keeps its final actor (tens of KB, float32) in its record: loaded, it takes the final
    model's deterministic actions, so deployment analyses need no re-training."""
    from uarl import records
    from uarl.rl import train as rl

    study = config.validate({"run": {"total_steps": 120, "duration": 4.0, "seeds": [2], "max_recorded": 0,
                                     **config.EDITION2_NUMERICS["run"]},
                             "algo": {"encoder": "privileged", "buffer_size": 500, "learning_starts": 40, "batch_size": 16,
                                      "net_arch": [16]}, "conditions": [{"name": "baseline"}]})
    P = SimpleNamespace(profile="test", rl=tmp_path / "rl", records=tmp_path / "results" / "runs", require_clean=False)
    spec = rl.specs(study, P)[0]
    out = rl.run(spec, threads=1)
    assert (out / rl.POLICY).stat().st_size < 100_000
    rec = records.export(spec)
    assert (rec / rl.POLICY).read_bytes() == (out / rl.POLICY).read_bytes()
    from uarl.rl import algos

    final = algos.get("ddpg").load(out / "final_model.zip", device="cpu")
    policy = rl.load_policy(spec, rec / rl.POLICY)
    rng = np.random.default_rng(0)
    obs = {"affordances": rng.normal(size=(8, len(A.NAMES))).astype(np.float32),
           "speed": rng.uniform(0, 10, size=(8, 1)).astype(np.float32)}
    np.testing.assert_allclose(policy.predict(obs, deterministic=True)[0], final.predict(obs, deterministic=True)[0], atol=1e-6)
