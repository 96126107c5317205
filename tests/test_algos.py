"""The algorithm as data (``algo.name``: ddpg, td3, sac through one registry), the previous action in
the observation, the final policy's evaluation, and the safe-RL cost in ``info``."""

import numpy as np
import pandas as pd
import pytest
from helpers import il_artifacts, run_paths, tiny_study

from uarl import behaviour, config, pipeline, records
from uarl.rl import algos
from uarl.rl import competence
from uarl.rl import train as rl
from uarl.config import ConfigError


@pytest.mark.parametrize("overrides, match", [
    ({"algo.name": "ppo"}, r"algo\.name='ppo'.*'ddpg', 'td3' or 'sac'"),
    ({"algo.name": "td3", "algo.actor_warmup": 100}, r"actor_warmup=100 is an option of ddpg only \(name='td3'\)"),
    ({"algo.name": "sac", "algo.action_noise": 0.2}, r"action_noise=0\.2 is an option of ddpg and td3 only \(name='sac'\)"),
    ({"algo.policy_delay": 3}, r"policy_delay=3 is an option of td3 only \(name='ddpg'\)"),
    ({"algo.ent_coef": "fixed"}, r"algo\.ent_coef"),
])
def test_bad_algorithm_options_fail_naming_the_parameter(overrides, match):
    with pytest.raises(ConfigError, match=match):
        config.load("smoke", overrides)


def test_the_old_section_name_reads_as_algo_and_both_are_refused():
    old = config.validate({"ddpg": {"gamma": 0.9}}, "old manifest")
    assert old.algo.gamma == 0.9 and old.algo.name == "ddpg"
    with pytest.raises(ConfigError, match=r"old manifest: give 'algo' only \('ddpg' is its old name\)"):
        config.validate({"ddpg": {"gamma": 0.9}, "algo": {"gamma": 0.9}}, "old manifest")


def test_a_run_identity_holds_only_the_options_its_algorithm_has():
    ddpg = pipeline.rl_run_params(config.load("v1"), config.load("v1").conditions[0], 0)["ddpg"]
    assert "name" not in ddpg and not {"policy_delay", "target_policy_noise", "ent_coef", "previous_action"} & set(ddpg)
    assert {"actor_warmup", "preact_l2", "action_noise"} <= set(ddpg)  # the first study's keys, unchanged
    td3 = pipeline.rl_run_params(s := config.load("v1", {"algo.name": "td3"}), s.conditions[0], 0)["ddpg"]
    assert td3["name"] == "td3" and {"policy_delay", "target_policy_noise", "action_noise"} <= set(td3)
    assert not {"actor_warmup", "preact_l2", "ent_coef"} & set(td3)
    sac = pipeline.rl_run_params(s := config.load("v1", {"algo.name": "sac"}), s.conditions[0], 0)["ddpg"]
    assert sac["name"] == "sac" and "ent_coef" in sac and not {"action_noise", "policy_delay"} & set(sac)
    keys = {n: pipeline.rl_run(s := config.load("smoke", {"algo.name": n}), _paths_of(), s.conditions[0], 0, {}).key
            for n in algos.ALGOS}
    assert len(set(keys.values())) == 3


def _paths_of():
    from types import SimpleNamespace

    return SimpleNamespace(profile="test", rl="/nonexistent", require_clean=False)


@pytest.mark.parametrize("name", ["td3", "sac"])
def test_td3_and_sac_train_resume_through_the_registry_and_evaluate_their_final_policy(tmp_path, name, monkeypatch):
    import tempfile

    sys_tmp = tmp_path / "system_tmp"
    sys_tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(sys_tmp))  # where stable-baselines3's default logger writes
    il, cal = il_artifacts(tmp_path)
    study = tiny_study(algo={"encoder": "il_features", "name": name, "previous_action": True},
                   run={"total_steps": 160, "eval_episodes_per_map": 1, "diagnostics_every": 40, "checkpoint_every": 80},
                   conditions=[{"name": "baseline"}])
    spec = rl.specs(study, run_paths(tmp_path), il, cal)[0]
    assert spec.algo == name
    assert rl.run(spec, threads=1, stop_after=100) == spec.artifact.staging  # stopped after its checkpoint at 80
    out = rl.run(spec, threads=1)  # resumed: the model loaded through the registry
    assert not list(sys_tmp.glob("SB3-*"))  # no empty folder of stable-baselines3's default logger per learn call
    man = spec.artifact.manifest()
    assert man["resumed_from"] == 80 and {f"algo.{name}", "observation.previous_action", "evaluation"} <= set(man["behaviour"])
    assert type(algos.get(name).load(out / "final_model.zip")).__name__ == name.upper()
    ev = pd.read_csv(out / rl.EVALUATION)
    assert list(ev.columns) == competence.EPISODE_COLUMNS
    assert list(ev["map"]) == ["track", "oval", "large"] and (ev["env_seed"] == competence.EVAL_SEED).all()
    assert (ev["limit"] == ev["termination"].isin(["distance", "time"])).all() and (ev["steps"] > 0).all()
    diag = pd.read_csv(out / rl.DIAGNOSTICS)
    late = diag[diag["step"] > study.algo.learning_starts]
    assert len(late) and np.isfinite(late[["q_mean", "actor_pre_tanh_abs_steer", "actor_steer_abs_mean"]].to_numpy()).all()
    # the record carries the evaluation
    spec2 = pipeline.RunSpec(spec.study, spec.condition, spec.seed, spec.artifact, spec.input_dirs, tmp_path / "records")
    d = records.export(spec2)
    assert (d / rl.EVALUATION).exists() and records.is_recorded(spec2)
    (d / rl.EVALUATION).write_text("policy\n")
    assert not records.is_recorded(spec2)  # a changed evaluation invalidates the record


def test_previous_action_is_the_action_just_taken_and_zero_at_an_episode_start():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from uarl.rl.encoder import PREVIOUS_ACTION, PreviousAction
    from uarl.scenario.sim import make_env

    venv = PreviousAction(DummyVecEnv([lambda: make_env("track", 32, duration=1.0)]))
    venv.seed(3)
    obs = venv.reset()
    assert (obs[PREVIOUS_ACTION] == 0).all() and "image" in obs
    a = np.array([[0.3, -0.2]], dtype=np.float32)
    for _ in range(10):
        obs, _, dones, infos = venv.step(a)
        if dones[0]:
            assert (obs[PREVIOUS_ACTION] == 0).all()  # the next episode's first state
            np.testing.assert_allclose(infos[0]["terminal_observation"][PREVIOUS_ACTION], a[0])
            break
        np.testing.assert_allclose(obs[PREVIOUS_ACTION], a)
    else:
        pytest.fail("the 1-s episode did not end")


def test_every_policy_meets_the_same_fixed_evaluation_episodes_and_the_expert_drives():
    kwargs = {"duration": 12.0}
    expert = competence.evaluate(competence.ExpertPolicy(), ["track"], 2, 32, kwargs)
    again = competence.evaluate(competence.ExpertPolicy(), ["track"], 2, 32, kwargs)
    pd.testing.assert_frame_equal(expert, again)  # fixed episodes: the same every time
    rand = competence.evaluate(competence.RandomPolicy(), ["track"], 2, 32, kwargs)
    assert list(rand["env_seed"]) == list(expert["env_seed"]) == competence.env_seeds(2)
    assert expert["limit"].all() and not expert["off_road"].any()  # the expert reaches the time limit, driving
    assert (expert["distance"] > 60).all() and (expert["mean_speed"] > 5).all()
    assert rand["distance"].mean() < expert["distance"].mean()
    t = competence.summarise(pd.concat([expert, rand]))
    assert list(t.columns) == ["policy", "map", *competence.TABLE_COLUMNS[2:]]
    assert t.set_index("policy").loc["expert", "limit_rate"] == 1.0
    with pytest.raises(ValueError, match="episodes_per_map=0"):
        competence.evaluate(competence.RandomPolicy(), ["track"], 0, 32, kwargs)


def test_info_reports_the_safe_rl_cost_beside_the_reward():
    from uarl.rl.reward import RewardCoefficients, _terms

    info = {"waypoints": 1, "crashed": True, "impact_speed": 6.0, "speed": 5.0}
    t = _terms(info, 0.5, 0.2, RewardCoefficients(l_risk=0.02))
    assert t["cost"] == pytest.approx(36.0) and t["cost_risk"] == pytest.approx(25.0 * 0.5)
    assert t["reward"] == pytest.approx(1.0 - 0.1 * 36.0 - 0.02 * 12.5)


def test_behaviour_declares_every_registered_algorithm():
    assert {algos.get(n).component for n in algos.ALGOS} <= set(behaviour.COMPONENTS)
    with pytest.raises(ValueError, match=r"algo\.name='ppo' is not an algorithm; allowed: \['ddpg', 'sac', 'td3'\]"):
        algos.get("ppo")


def test_every_algorithm_is_declared_once_with_its_options_and_built_by_the_same_name():
    """``uarl.algorithms`` declares each algorithm and its own options; ``uarl.rl.algos`` builds exactly those; the
    configuration refuses an option of another algorithm naming the ones that have it, and leaves it out of the
    identity of a run of another one."""
    from uarl import algorithms, config
    from uarl.rl import algos

    assert set(algos.ALGOS) == set(algorithms.ALGORITHMS)
    fields = set(config.AlgoConfig.model_fields)
    some = algorithms.options_of_some()
    assert set(some) <= fields and some["action_noise"] == ("ddpg", "td3") and some["demonstrations"] == ("ddpg",)
    assert algos.get("sac").explores_by_noise is False and algos.get("ddpg").explores_by_noise
    with pytest.raises(ValueError, match="policy_delay=3 is an option of td3 only .*allowed algorithms: ddpg, td3, sac"):
        config.AlgoConfig(name="ddpg", policy_delay=3)
    with pytest.raises(ValueError, match="algo.name='ppo' is not an algorithm; allowed: \\['ddpg', 'sac', 'td3'\\]"):
        algos.get("ppo")
    for name in algorithms.ALGORITHMS:
        ident = config.AlgoConfig(name=name).__identity__()
        others = {o for o, owners in some.items() if name not in owners}
        assert not others & set(ident), name  # (an option at its neutral value stays out of its own identity too)
    assert "policy_delay" in config.AlgoConfig(name="td3").__identity__() and "ent_coef" in config.AlgoConfig(name="sac").__identity__()
