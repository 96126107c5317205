"""The expert's demonstrations (``uarl.rl.demos``) and the options that learn from them (``uarl.rl.ddpg``)."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import torch as th

from uarl import config
from uarl.rl import competence, demos
from uarl.rl import train as rl

DEMOS = {"data": {"transitions": 160}, "clone_epochs": 8, "critic_warmup": 10, "share": 0.5, "bc_weight": 2.5,
         "q_filter": True}


def _study(demonstrations=None, affordances="lane", run=None, **algo):
    return config.validate({
        "env": {"obstacles": 12, "obstacle_min_gap": 8.0},
        "perception": {"affordances": affordances},
        "run": {"total_steps": 160, "n_envs": 2, "duration": 5.0, "checkpoint_every": 10**6, "seeds": [1],
                "max_recorded": 0, "diagnostics_every": 40, **(run or {})},
        "algo": {"encoder": "privileged", "history": 2, "buffer_size": 500, "learning_starts": 60, "batch_size": 16,
                 "net_arch": [16], **({"demonstrations": demonstrations} if demonstrations else {}), **algo},
        "conditions": [{"name": "baseline"}]})


def _spec(tmp_path, demonstrations=DEMOS, where="rl", affordances="lane", run=None, **algo):
    return rl.specs(_study(demonstrations, affordances, run, **algo),
                    SimpleNamespace(profile="test", rl=Path(tmp_path) / where, require_clean=False))[0]


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    """One tiny set of demonstrations and the run spec it belongs to."""
    spec = _spec(tmp_path_factory.mktemp("demos"))
    art = demos.demonstrations(spec, progress=False)
    return spec, art, demos.load(art.dir)


# ---- the artifact -------------------------------------------------------------------------
def test_the_demonstrations_key_names_every_parameter_that_determines_them(tmp_path):
    base = demos.artifact(_spec(tmp_path)).key
    for change in ({"transitions": 200}, {"dart_fraction": 0.25}, {"dart_sd": 0.2}, {"dart_rho": 0.5}, {"seed": 3}):
        assert demos.artifact(_spec(tmp_path, {**DEMOS, "data": {**DEMOS["data"], **change}})).key != base, change
    assert demos.artifact(_spec(tmp_path, history=3)).key != base  # what the agent sees
    assert demos.artifact(_spec(tmp_path, previous_action=True)).key != base
    assert demos.artifact(_spec(tmp_path, affordances="ego")).key != base
    # how the agent learns from them is not what they are: the same demonstrations
    for learner in ({"clone_epochs": 3}, {"critic_warmup": 0}, {"share": 0.25}, {"bc_weight": 1.0}):
        assert demos.artifact(_spec(tmp_path, {**DEMOS, **learner})).key == base, learner
    assert demos.artifact(_spec(tmp_path, learning_rate=3e-4)).key == base
    # and the run's key follows both
    assert _spec(tmp_path).artifact.key != _spec(tmp_path, {**DEMOS, "share": 0.25}).artifact.key
    assert "algo.demonstrations" in _spec(tmp_path).artifact.behaviour
    assert "algo.demonstrations" not in _spec(tmp_path, None).artifact.behaviour


def test_episode_seeds_are_disjoint_from_the_evaluation_episodes_and_dart_takes_its_share():
    seeds = {demos.demo_seed(0, m, e) for m in range(2) for e in range(500)}
    assert len(seeds) == 1000 and min(seeds) >= demos.MIN_SEED
    assert not seeds & set(competence.env_seeds(10_000))
    assert demos.demo_seed(0, 0, 0) != demos.demo_seed(1, 0, 0)
    for f in (0.0, 0.25, 0.5, 1.0):
        assert sum(demos.noisy(e, f) for e in range(40)) == round(40 * f)
    assert [demos.noisy(e, 0.5) for e in range(4)] == [False, True, False, True]


def test_the_demonstrations_hold_what_the_agent_sees_the_expert_command_and_the_reward_parts(collected):
    spec, art, D = collected
    eps = pd.read_csv(art.dir / demos.EPISODES)
    assert len(D) == eps["steps"].sum() >= 160
    assert set(D.obs) == {"affordances", "speed"} and D.obs["affordances"].shape[1] == 2 * 23  # lane set, history 2
    assert np.isfinite(D.commands).all() and np.abs(D.commands).max() <= 1.0 + 1e-6
    clean = np.repeat(~eps["dart"].to_numpy(), eps["steps"].to_numpy())
    assert np.array_equal(D.actions[clean], D.commands[clean])  # clean episodes execute the command
    assert not np.allclose(D.actions[~clean], D.commands[~clean])  # DART episodes perturb it; the label stays
    # within an episode the next observation is the following row's observation
    ends = np.cumsum(eps["steps"].to_numpy()) - 1
    inner = np.setdiff1d(np.arange(len(D) - 1), ends)
    assert np.array_equal(D.next_obs["affordances"][inner], D.obs["affordances"][inner + 1])
    # terminations are the collisions and departures, never the time limit
    assert D.terminations.sum() == eps["termination"].isin(["collision", "off_road"]).sum()
    # the stored reward is the run's, recomputed from its parts as on the agent's own steps
    from minari import MinariDataset

    rewards = np.concatenate([e.rewards for e in MinariDataset(art.dir / demos.MINARI_DIR).iterate_episodes()])
    assert np.allclose(D.reward(spec.coefficients()), rewards, atol=1e-5)
    from uarl.rl.reward import RewardCoefficients

    with pytest.raises(ValueError, match="no risk factor"):
        D.reward(RewardCoefficients(l_risk=0.1))
    # the first observation is the privileged affordances of the episode's reset state, as the agent's encoder builds them
    from uarl.scenario import affordances as A
    from uarl.scenario.sim import make_env

    env = make_env(eps["map"][0], spec.study.env.image_size, **spec.study.env.env_kwargs(spec.study.run.duration))
    env.reset(seed=int(eps["env_seed"][0]))
    first = np.asarray(A.affordances(env, "lane"), np.float32)
    assert np.allclose(D.obs["affordances"][0], np.r_[first, first], atol=1e-6)


def test_a_stale_or_corrupt_demonstration_set_is_rebuilt_not_read(collected):
    spec, art, _ = collected
    part = next((art.dir / demos.MINARI_DIR).rglob("*.arrow"), None) or next(
        f for f in (art.dir / demos.MINARI_DIR).rglob("*") if f.is_file() and f.suffix not in (".json",))
    assert art.is_valid()
    blob = part.read_bytes()
    part.write_bytes(blob[:-1] + bytes([blob[-1] ^ 1]))
    assert not art.is_valid()
    again = demos.demonstrations(spec, progress=False)
    assert again.is_valid() and part.read_bytes() == blob  # the same content, made again


# ---- the learner --------------------------------------------------------------------------
def _model(spec, D):
    venv = rl.make_vec_env(spec, None)
    model = rl._new_model(spec, venv)
    model.attach_demonstrations(D, spec.coefficients(), spec.study.algo.demonstrations, spec.seed)
    return model, venv


def _label_error(model, D) -> float:
    from stable_baselines3.common.utils import obs_as_tensor

    with th.no_grad():
        a, _ = model._actor_output(obs_as_tensor(D.obs, model.device))
    return float(((a.numpy() - np.clip(D.commands, -1, 1)) ** 2).mean())


def test_cloning_brings_the_actor_to_the_experts_commands_and_copies_the_target(collected):
    spec, _, D = collected
    model, _ = _model(spec, D)
    before = _label_error(model, D)
    losses = model.clone(30, 1e-2, 64, seed=0)
    assert losses[-1] < 0.5 * losses[0] and _label_error(model, D) < 0.5 * before
    for p, q in zip(model.actor.parameters(), model.actor_target.parameters()):
        assert th.equal(p, q)


def test_the_batch_holds_the_declared_share_of_demonstrations(collected):
    spec, _, D = collected
    model, venv = _model(spec, D)
    model.learn(40, progress_bar=False)  # some replay to draw from
    obs, actions, *_, labels = model._batch(16)
    assert model.demo_rows == 8 and len(labels) == 8 and len(actions) == 16
    demo_rows = {tuple(r) for r in D.obs["affordances"]}
    assert all(tuple(r) in demo_rows for r in obs["affordances"][8:].numpy())
    assert not any(tuple(r) in demo_rows for r in obs["affordances"][:8].numpy())
    none = _spec(spec.artifact.root.parent, {**DEMOS, "share": 0.0, "bc_weight": 0.0, "q_filter": False}, where="r0")
    m0, _ = _model(none, D)
    m0.learn(40, progress_bar=False)
    assert m0.demo_rows == 0 and m0._batch(16)[-1] is None


def test_the_actor_loss_is_td3_bc_with_the_q_filter_where_it_should_mask(collected):
    spec, _, D = collected
    model, _ = _model(spec, D)
    b = model._demo_rows(16)
    target = th.linspace(-0.5, 0.5, 16)[:, None].repeat(1, 2)

    def q1(obs, a):  # a critic that prefers actions near ``target``
        return -(a - target[: len(a)]).pow(2).sum(1, keepdim=True) * 10.0

    model.critic.q1_forward = q1
    loss = model._actor_loss(b["obs"], b["labels"])
    action, _ = model._actor_output(b["obs"])
    q = q1(b["obs"], action)
    keep = (q1(b["obs"], b["labels"]) > q).float()
    want = -2.5 / q.abs().mean() * q.mean() + (keep * (action - b["labels"]).pow(2).sum(1, keepdim=True)).mean()
    assert loss.item() == pytest.approx(want.item(), rel=1e-6)
    assert model.last_actor_terms["q_filter_kept"] == pytest.approx(keep.mean().item())
    assert 0 < keep.mean().item() < 1  # it masks some rows and keeps others
    # without the Q-filter every demonstration row's cloning error counts
    model.demo_options = model.demo_options.model_copy(update={"q_filter": False})
    loss_all = model._actor_loss(b["obs"], b["labels"])
    assert model.last_actor_terms["q_filter_kept"] == 1.0 and loss_all.item() > loss.item()


def test_a_frozen_actor_does_not_move_and_a_cloned_one_acts_from_the_first_step(collected):
    spec, _, D = collected
    frozen = _spec(spec.artifact.root.parent, where="frozen", actor_warmup=10**6)
    model, _ = _model(frozen, D)
    model.learn(100, progress_bar=False)  # 40 updates after learning_starts
    assert model._n_updates > 0
    model.clone(1, 1e-3, 64, seed=0)  # the clone moves it; the RL updates of warm-up must not
    before = [p.clone() for p in model.actor.parameters()]
    model.train(20, 16)
    assert all(th.equal(p, q) for p, q in zip(before, model.actor.parameters()))
    # the cloned actor acts before learning_starts (no exploration noise: exactly its deterministic action)
    model.action_noise = None
    model._last_obs = {k: v[:2] for k, v in D.obs.items()}
    model.num_timesteps = 0
    act, _ = model._sample_action(model.learning_starts, None, 2)
    want, _ = model.predict(model._last_obs, deterministic=True)
    assert np.allclose(act, want)
    plain = _spec(spec.artifact.root.parent, {**DEMOS, "clone_epochs": 0}, where="plain")
    m2, _ = _model(plain, D)
    m2.action_noise, m2._last_obs, m2.num_timesteps = None, model._last_obs, 0
    a2, _ = m2._sample_action(m2.learning_starts, None, 2)
    w2, _ = m2.predict(model._last_obs, deterministic=True)
    assert not np.allclose(a2, w2)  # without a clone: stable-baselines3's random warm-up


def test_a_run_with_demonstrations_trains_records_its_pretraining_and_resumes_exactly(tmp_path):
    whole = rl.run(_spec(tmp_path, where="whole"), threads=1)
    pre = pd.read_csv(whole / rl.PRETRAINING)
    clone = pre[pre.phase == "clone"]["loss"].to_numpy()
    assert len(clone) == DEMOS["clone_epochs"] and clone[-1] < clone[0]
    assert (pre.phase == "critic_warmup").sum() == DEMOS["critic_warmup"]
    s = _spec(tmp_path, where="resumed", run={"checkpoint_every": 80})
    rl.run(s, threads=1, stop_after=100)
    out = rl.run(s, threads=1)
    for f in ("episodes.csv", "diagnostics.csv"):
        assert (out / f).read_bytes() == (whole / f).read_bytes(), f
    assert (out / rl.POLICY).read_bytes() == (whole / rl.POLICY).read_bytes()
