import math

import numpy as np
import pytest
from pydantic import ValidationError

from uarl.rl.reward import RewardCoefficients, RiskAwareReward, RiskAwareVecReward, reward_terms
from uarl.risk.estimators import RiskOutput
from uarl.scenario.sim import make_env


@pytest.mark.parametrize(
    "r_task, crashed, v_impact, v, g",
    [(3, False, 0.0, 8.0, 0.1), (0, True, 4.5, 2.0, 0.2), (1, False, 0.0, 0.0, 0.5), (2, True, 9.0, 9.0, 0.0)],
)
def test_reward_is_the_paper_formula(r_task, crashed, v_impact, v, g):
    k = RewardCoefficients(l_task=1.5, l_coll=0.2, l_risk=0.05)
    t = reward_terms(r_task, crashed, v_impact, v, g, k)
    expected = 1.5 * r_task - 0.2 * v_impact**2 * float(crashed) - 0.05 * v**2 * g
    assert math.isclose(t["reward"], expected, rel_tol=1e-12, abs_tol=1e-12)
    assert t["c_coll"] == (v_impact**2 if crashed else 0.0) and math.isclose(t["c_risk"], v**2 * g)


def test_baseline_has_no_risk_term():
    t = reward_terms(1, False, 0.0, 9.0, float("nan"), RewardCoefficients(l_task=1.0, l_coll=0.1, l_risk=0.0))
    assert t["c_risk"] == 0.0 and t["reward"] == 1.0


def test_a_nan_risk_factor_is_an_error_not_a_nan_reward():
    with pytest.raises(ValueError, match=r"risk factor g=nan"):
        reward_terms(1, False, 0.0, 5.0, float("nan"), RewardCoefficients(l_risk=0.1))


@pytest.mark.parametrize("name", ["l_task", "l_coll", "l_risk"])
def test_bad_coefficients_fail_with_their_name(name):
    with pytest.raises(ValidationError, match=name):
        RewardCoefficients(**{name: -1.0})
    with pytest.raises(ValidationError, match="not a boolean"):
        RewardCoefficients(**{name: True})
    assert getattr(RewardCoefficients(**{name: np.float32(0.5)}), name) == 0.5


class FixedRisk:
    def __init__(self, value):
        self.value, self.batch_sizes = value, []

    def __call__(self, images, infos):
        assert images.dtype == np.uint8 and images.ndim == 4 and len(infos) == len(images)
        self.batch_sizes.append(len(images))
        g = np.full(len(images), self.value)
        return RiskOutput(g, g * 10)


def test_gym_wrapper_puts_terms_in_info():
    env = RiskAwareReward(make_env("oval"), RewardCoefficients(l_risk=0.1), FixedRisk(0.2))
    env.reset(seed=0)
    _, r, *_, info = env.step(np.array([0.3, 0.0], np.float32))
    assert {"r_task", "c_coll", "c_risk", "g", "signal", "reward"} <= set(info) and info["signal"] == pytest.approx(2.0)
    assert r == pytest.approx(info["r_task"] - 0.1 * info["speed"] ** 2 * 0.2 - 0.1 * info["c_coll"])


def test_vec_wrapper_scores_all_envs_in_one_call():
    from stable_baselines3.common.vec_env import DummyVecEnv

    est = FixedRisk(0.3)
    venv = RiskAwareVecReward(DummyVecEnv([lambda: make_env("oval"), lambda: make_env("track")]), RewardCoefficients(l_risk=0.05), est)
    venv.seed(0)
    venv.reset()
    for _ in range(5):
        venv.step_async(np.array([[0.3, 0.0], [0.3, 0.0]], np.float32))
        _, rewards, _, infos = venv.step_wait()
    assert est.batch_sizes == [2] * 5
    assert all(i["g"] == pytest.approx(0.3) for i in infos)


def test_risk_without_estimator_fails():
    with pytest.raises(ValueError, match="needs a risk estimator"):
        RiskAwareReward(make_env("oval"), RewardCoefficients(l_risk=0.1))


class CountingRisk:
    """g = the step count of the call (so a held value is visible)."""

    def __init__(self):
        self.calls = []

    def __call__(self, images, infos):
        from uarl.risk.estimators import RiskOutput

        self.calls.append(len(images))
        g = np.full(len(images), float(len(self.calls)))
        return RiskOutput(g, g.copy())


def test_risk_every_k_steps_holds_the_value_and_rescores_every_episode_end():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from uarl.scenario.sim import make_env as mk

    est = CountingRisk()
    venv = RiskAwareVecReward(DummyVecEnv([lambda: mk("oval", duration=1.0)]), RewardCoefficients(l_risk=0.05), est, every=3)
    venv.seed(0)
    venv.reset()
    seen = []
    for _ in range(12):
        venv.step_async(np.array([[0.3, 0.0]], np.float32))
        _, _, dones, infos = venv.step_wait()
        seen.append((infos[0]["g"], bool(dones[0])))
    # 1 s episodes at 5 Hz: 5 steps each; scored at steps 1, 4 and the last (5) of every episode
    assert [g for g, _ in seen[:5]] == [1, 1, 1, 2, 3] and seen[4][1]
    assert [g for g, _ in seen[5:10]] == [4, 4, 4, 5, 6] and seen[9][1]
    assert len(est.calls) == 7 < 12


def test_risk_every_must_be_a_positive_integer():
    from stable_baselines3.common.vec_env import DummyVecEnv

    with pytest.raises(ValueError, match="every=0"):
        RiskAwareVecReward(DummyVecEnv([lambda: make_env("oval")]), RewardCoefficients(l_risk=0.05), FixedRisk(0.1), every=0)


def test_aligned_risk_schedule_scores_the_environments_together():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from uarl.scenario.sim import make_env as mk

    def calls(aligned: bool) -> list[int]:
        est = CountingRisk()
        # episodes of different lengths (4.0 s and 5.4 s): per-episode schedules drift apart
        venv = RiskAwareVecReward(DummyVecEnv([lambda: mk("oval", duration=4.0), lambda: mk("track", duration=5.4)]),
                                  RewardCoefficients(l_risk=0.05), est, every=2, aligned=aligned)
        venv.seed(0)
        venv.reset()
        for _ in range(120):
            venv.step_async(np.array([[0.3, 0.0], [0.3, 0.0]], np.float32))
            _, _, _, infos = venv.step_wait()
            assert all(math.isfinite(i["g"]) for i in infos)
        return est.calls

    drift, aligned = calls(False), calls(True)
    assert sum(b == 2 for b in aligned) > 2 * sum(b == 2 for b in drift)  # batched forwards
    assert sum(aligned) >= sum(drift) - 4  # every state still scored at least every 2nd step
    assert len(aligned) < len(drift)  # fewer calls


def test_folded_batchnorm_is_the_same_network_up_to_rounding():
    import torch

    from uarl.imitation.model import ResNet18Dropout, fold_batchnorm, mc_dropout
    from uarl.imitation.uncertainty import mc_samples

    torch.manual_seed(0)
    m = ResNet18Dropout(0.3, width=16)
    for bn in [x for x in m.modules() if isinstance(x, torch.nn.BatchNorm2d)]:  # non-trivial statistics
        bn.running_mean.uniform_(-0.5, 0.5), bn.running_var.uniform_(0.5, 2.0), bn.weight.data.uniform_(0.5, 1.5)
    m.eval()
    f = fold_batchnorm(m)
    assert not any(isinstance(x, torch.nn.BatchNorm2d) for x in f.modules())
    x = torch.rand(3, 3, 64, 64)
    torch.testing.assert_close(f(x), m(x), rtol=1e-4, atol=1e-5)
    torch.manual_seed(1)
    a = mc_samples(m, x, 8)
    torch.manual_seed(1)
    b = mc_samples(f, x, 8)  # the same dropout masks: the same draws up to rounding
    torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    assert m.training is False and any(isinstance(x, torch.nn.BatchNorm2d) for x in m.modules())  # the original untouched
    with mc_dropout(f):
        pass


class _ScriptedVec:
    """A vector env of ``n`` environments whose episodes end where ``dones`` says (no simulator)."""

    def __init__(self, dones):
        import gymnasium as gym

        self.dones, self.k = np.asarray(dones, bool), 0
        self.num_envs = self.dones.shape[1]
        self.observation_space = gym.spaces.Dict({"image": gym.spaces.Box(0, 255, (3, 2, 2), np.uint8)})
        self.action_space = gym.spaces.Box(-1, 1, (2,), np.float32)
        self.render_mode = None

    def reset(self):
        return {"image": np.zeros((self.num_envs, 3, 2, 2), np.uint8)}

    def step_async(self, actions):
        pass

    def step_wait(self):
        d = self.dones[self.k]
        self.k += 1
        infos = [{"waypoints": 0, "crashed": False, "impact_speed": 0.0, "speed": 1.0, "env": i, "step": self.k - 1}
                 for i in range(self.num_envs)]
        return self.reset(), np.zeros(self.num_envs), d.copy(), infos


@pytest.mark.parametrize("every,aligned", [(1, False), (3, False), (4, True), (2, True)])
def test_the_reward_scores_the_steps_the_log_reader_says_it_scored(every, aligned):
    """One rule (``uarl.rl.schedule.scored``): on a trace of random episode ends, the states the reward wrapper sends
    to its estimator are exactly those ``uarl.rl.logs.scored`` reads from each episode's steps."""
    from uarl.rl import logs

    rng = np.random.default_rng(every)
    dones = rng.random((200, 3)) < 0.08

    seen = set()

    def recorder(images, infos):
        from uarl.risk.estimators import RiskOutput

        seen.update((i["step"], i["env"]) for i in infos)
        return RiskOutput(np.zeros(len(images)), np.zeros(len(images)))

    venv = RiskAwareVecReward(_ScriptedVec(dones), RewardCoefficients(l_risk=0.05), recorder, every=every, aligned=aligned)
    venv.reset()
    for _ in range(len(dones)):
        venv.step_wait()
    want = set()
    for i in range(3):
        ends = np.flatnonzero(dones[:, i])
        start = 0
        for end in [*ends, len(dones) - 1]:
            steps = np.arange(start, end + 1)
            t, last = steps - start, steps == end
            if end == len(dones) - 1 and not dones[end, i]:
                last = np.zeros_like(last)  # the trace ends in mid-episode
            for k in steps[logs.scored(t, last, every, steps + 1 if aligned else None)]:
                want.add((int(k), i))
            start = end + 1
            if start >= len(dones):
                break
    assert seen == want
