"""Common random numbers (``run.common_random_numbers``, ``uarl.rl.crn``): paired seeds meet the same scenes,
noise streams depend on the seed alone and survive checkpoints."""


import numpy as np
import pandas as pd
import pytest
from helpers import check_logs, il_artifacts, run_paths, tiny_study

from uarl import config
from uarl.rl import logs
from uarl.rl import train as rl


def test_seeds_are_paired_across_conditions_during_the_warm_up(tmp_path):
    """Seed k gives every condition the same warm-up actions, traffic and starts: up to
    learning_starts the trajectories of a baseline and a risk-penalised run are identical
    (only their rewards differ), whatever the estimator consumes of torch's random stream."""
    study = tiny_study(run={"total_steps": 200}, algo={"learning_starts": 120},
                   conditions=[{"name": "baseline"}, {"name": "aware", "l_risk": 0.05, "risk": {"estimator": "mc_dropout", "params": {"N": 4}}},
                               {"name": "constant", "l_risk": 0.05, "risk": {"estimator": "constant"}}])
    il, cal = il_artifacts(tmp_path)
    runs = rl.specs(study, run_paths(tmp_path), il, cal)
    for r in runs:
        rl.run(r, threads=1)
    steps = logs.load_steps(runs)
    warm = steps[steps["step"] <= 120]
    cols = ["step", "env", "t", "speed", "throttle", "steering", "distance", "gap", "lateral_offset"]
    by = {c: warm[warm["condition"] == c][cols].reset_index(drop=True) for c in ("baseline", "aware", "constant")}
    assert len(by["baseline"]) > 100
    pd.testing.assert_frame_equal(by["baseline"], by["aware"])
    pd.testing.assert_frame_equal(by["baseline"], by["constant"])
    rewards = {c: warm[warm["condition"] == c]["reward"].to_numpy() for c in by}
    assert not np.allclose(rewards["baseline"], rewards["aware"])  # the penalty is there, the driving is the same


def test_paired_runs_meet_the_same_scene_episode_by_episode(tmp_path):
    """Common random numbers, as they are: episode k of env i starts from the same scene in the
    baseline and a risk condition of one seed, after learning_starts too (the env's generator is
    drawn only at a reset), even though the two policies and their episode lengths differ."""
    il, cal = il_artifacts(tmp_path)
    conditions = [{"name": "baseline"}, {"name": "constant", "l_risk": 0.5, "risk": {"estimator": "constant"}}]
    study = tiny_study(algo={"encoder": "il_features", "learning_starts": 40}, run={"total_steps": 240}, conditions=conditions)
    first, actions = {}, {}
    for spec in rl.specs(study, run_paths(tmp_path), il, cal):
        d = rl.run(spec, threads=1)
        ep = pd.read_csv(d / rl.EPISODES)
        steps = pd.read_parquet(d / rl.STEPS)
        actions[spec.condition.name] = steps.set_index(["step", "env"])["throttle"]
        f = steps[steps["t"] == 0].merge(ep[["episode", "env", "length"]], on="episode", suffixes=("", "_ep"))
        f["k"] = f.groupby("env").cumcount()
        first[spec.condition.name] = f.set_index(["env", "k"])
    both = first["baseline"].index.intersection(first["constant"].index)
    assert len(both) >= 8
    a, b = first["baseline"].loc[both], first["constant"].loc[both]
    common = actions["baseline"].index.intersection(actions["constant"].index)
    assert (actions["baseline"].loc[common] != actions["constant"].loc[common]).any()  # the runs differ ...
    # ... yet every episode starts alike (speed drawn in [3, 6] m/s), up to the first action of two policies
    np.testing.assert_allclose(a["speed"], b["speed"], atol=0.1)


def test_episode_seeds_make_an_episode_the_same_whenever_it_starts():
    from uarl.rl import crn
    from uarl.scenario.sim import make_env

    seeds = {crn.episode_seed(s, i, k) for s in (0, 1) for i in (0, 1) for k in range(50)}
    assert len(seeds) == 200  # distinct per run seed, env and episode
    a, b = (crn.EpisodeSeeds(make_env("track", 32, duration=5.0), seed=7, env_index=1) for _ in range(2))
    a.reset(seed=123), b.reset(seed=456)  # the caller's seed is overridden
    for env, n in ((a, 3), (b, 17)):  # episode 0 ends at different steps in the two runs
        for _ in range(n):
            env.step(env.action_space.sample())
    (oa, ia), (ob, ib) = a.reset(), b.reset()
    assert ia["episode_seed"] == ib["episode_seed"] == crn.episode_seed(7, 1, 1)
    np.testing.assert_array_equal(oa["image"], ob["image"])
    assert oa["image"].std() > 0  # not a blank frame
    other = crn.EpisodeSeeds(make_env("track", 32, duration=5.0), seed=8, env_index=1, start=1)
    assert not np.array_equal(other.reset()[0]["image"], oa["image"])  # another run seed: another episode


def test_stream_noise_depends_on_the_seed_alone_and_survives_a_checkpoint():
    import cloudpickle

    from uarl.rl.crn import StreamNoise

    a, b, c = StreamNoise(3, np.full(2, 0.15)), StreamNoise(3, np.full(2, 0.15)), StreamNoise(4, np.full(2, 0.15))
    np.random.seed(0)
    first = [a() for _ in range(5)]
    np.random.seed(1)  # the global generator is not its stream
    b.reset()  # an episode's end does not restart it
    assert np.array_equal(np.stack(first), np.stack([b() for _ in range(5)]))
    assert not np.array_equal(np.stack(first), np.stack([c() for _ in range(5)]))
    restored = cloudpickle.loads(cloudpickle.dumps(a))  # saved with the model at a checkpoint
    assert np.array_equal(restored(), a()) and np.std(first) > 0.05


@pytest.mark.parametrize("stream", [True, False])
def test_correlated_noise_keeps_its_sd_lasts_its_correlation_and_runs_on_across_resets(stream):
    import cloudpickle

    from uarl.rl.crn import CorrelatedNoise, StreamNoise

    sigma = np.array([0.15, 0.3])
    white = StreamNoise(3, sigma)
    np.random.seed(0)
    noise = StreamNoise(3, sigma, rho=0.9) if stream else CorrelatedNoise(sigma, 0.9)
    x = np.stack([noise() for _ in range(20_000)])
    assert x.std(axis=0) == pytest.approx(sigma, rel=0.1)  # the stationary sd is action_noise's
    lag1 = [np.corrcoef(x[:-1, j], x[1:, j])[0, 1] for j in range(2)]
    assert lag1 == pytest.approx([0.9, 0.9], abs=0.03)
    w = np.stack([white() for _ in range(20_000)])
    assert abs(np.corrcoef(w[:-1, 0], w[1:, 0])[0, 1]) < 0.03  # rho 0: white, as every earlier run's
    copy = cloudpickle.loads(cloudpickle.dumps(noise))  # the process state travels with the checkpoint (and
    state = np.random.get_state()  # numpy's global generator with the resume's capture, uarl.rl.resume)
    again = copy()
    np.random.set_state(state)
    assert np.array_equal(again, noise())
    prev = noise.prev.copy()
    noise.reset()  # an episode's end, or a learn call at a checkpoint: the process goes on where it stood
    assert np.array_equal(noise.prev, prev)
    with pytest.raises(ValueError, match="noise_correlation"):
        CorrelatedNoise(sigma, 1.0)


def test_noise_correlation_is_an_option_of_the_noisy_algorithms_and_neutral_at_0():
    from uarl import behaviour

    base = config.validate({"algo": {"name": "ddpg"}})
    assert behaviour.identity(config.validate({"algo": {"noise_correlation": 0.0}}).algo) == behaviour.identity(base.algo)
    assert behaviour.identity(config.validate({"algo": {"noise_correlation": 0.9}}).algo) != behaviour.identity(base.algo)
    with pytest.raises(config.ConfigError, match="noise_correlation=0.9 is an option of ddpg and td3 only"):
        config.validate({"algo": {"name": "sac", "noise_correlation": 0.9}})
    with pytest.raises(config.ConfigError, match="noise_correlation"):
        config.validate({"algo": {"noise_correlation": 1.0}})


@pytest.mark.parametrize("estimator", ["mc_dropout", "mc_dropout_fast"])
def test_an_estimator_in_a_private_torch_stream_leaves_the_global_stream_alone(tmp_path, estimator):
    import torch

    from uarl.risk.estimators import RiskContext, build
    from uarl.rl import crn

    il, _ = il_artifacts(tmp_path)
    est = crn.private(build(estimator, {"p": 0.3, "N": 4}, RiskContext(il_dir=il.dir, seed=0)), seed=5)
    images = np.random.default_rng(0).integers(0, 255, (2, 3, 64, 64), dtype=np.uint8)
    torch.manual_seed(11)
    before = torch.get_rng_state().clone()
    v1, v2 = est(images, [{}, {}]).signal, est(images, [{}, {}]).signal
    assert torch.equal(torch.get_rng_state(), before)  # the algorithm's stream: untouched
    assert not np.allclose(v1, v2)  # its own stream advances: new masks each call
    again = crn.private(build(estimator, {"p": 0.3, "N": 4}, RiskContext(il_dir=il.dir, seed=0)), seed=5)
    torch.manual_seed(99)  # whatever the global state, the private stream is the seed's
    np.testing.assert_allclose(again(images, [{}, {}]).signal, v1)


def test_paired_runs_with_common_random_numbers_share_their_episodes(tmp_path):
    from uarl.rl import crn

    conditions = [{"name": "baseline"},
                  {"name": "constant", "l_risk": 3.0, "risk": {"estimator": "constant", "params": {"g": 1.0}}}]
    study = tiny_study(conditions=conditions, run={"common_random_numbers": True, "total_steps": 300})
    plain = tiny_study(conditions=conditions)
    runs, off = rl.specs(study, run_paths(tmp_path)), rl.specs(plain, run_paths(tmp_path / "off"))
    assert runs[0].artifact.key != off[0].artifact.key  # a behaviour of its own
    assert "common_random_numbers" in runs[0].artifact.behaviour and "common_random_numbers" not in off[0].artifact.behaviour
    eps = []
    for r in runs:
        stopped = rl.run(r, threads=1, stop_after=150)  # and resumed from its checkpoint at 100
        assert stopped == r.artifact.staging
        ep, _ = check_logs(rl.run(r, threads=1), study.run.total_steps)
        eps.append(ep)
        for i, g in ep.groupby("env"):  # env i's episodes are its seeds in order, none drawn twice
            ks = [next(k for k in range(200) if crn.episode_seed(3, i, k) == s) for s in g["episode_seed"]]
            assert ks == sorted(set(ks)) and ks[0] == 0
    a, b = eps
    assert not a[["end_step", "length"]].equals(b[["end_step", "length"]])  # the runs did differ
    for i in (0, 1):
        sa, sb = (e[e["env"] == i]["episode_seed"].to_numpy() for e in (a, b))
        n = min(len(sa), len(sb))
        assert n >= 2 and np.array_equal(sa[:n], sb[:n])  # the same episodes, whenever each started

