import math

import numpy as np
import pytest

from uarl.reward import RewardCoefficients, RiskAwareReward, RiskAwareVecReward, reward_terms
from uarl.sim import make_env


@pytest.mark.parametrize(
    "r_task, crashed, v_impact, v, var",
    [(3, False, 0.0, 8.0, 0.01), (0, True, 4.5, 2.0, 0.04), (1, False, 0.0, 0.0, 0.5), (2, True, 9.0, 9.0, 0.0)],
)
def test_reward_is_the_paper_formula(r_task, crashed, v_impact, v, var):
    k = RewardCoefficients(l_task=1.5, l_coll=0.2, l_risk=0.05)
    t = reward_terms(r_task, crashed, v_impact, v, var, k)
    expected = 1.5 * r_task - 0.2 * v_impact**2 * float(crashed) - 0.05 * v**2 * math.tanh(math.sqrt(var))
    assert math.isclose(t["reward"], expected, rel_tol=1e-12, abs_tol=1e-12)
    assert t["c_coll"] == (v_impact**2 if crashed else 0.0)
    assert math.isclose(t["c_risk"], v**2 * math.tanh(math.sqrt(var)))


def test_baseline_has_no_risk_term():
    t = reward_terms(1, False, 0.0, 9.0, 0.3, RewardCoefficients(1.0, 0.1, 0.0))
    assert t["c_risk"] == 0.0 and t["reward"] == 1.0


@pytest.mark.parametrize("name", ["l_task", "l_coll", "l_risk"])
def test_negative_coefficient_fails_with_its_name(name):
    with pytest.raises(ValueError, match=f"{name}=-1"):
        RewardCoefficients(**{name: -1.0})


class ConstantVariance:
    def __init__(self, value):
        self.value, self.calls, self.batch_sizes = value, 0, []

    def __call__(self, images):
        assert images.dtype == np.uint8 and images.ndim == 4
        self.calls += 1
        self.batch_sizes.append(len(images))
        return np.full(len(images), self.value)


def test_gym_wrapper_puts_every_term_in_info():
    est = ConstantVariance(0.09)
    env = RiskAwareReward(make_env("oval"), RewardCoefficients(1.0, 0.1, 0.5), est)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.array([0.5, 0.0], np.float32))
    for key in ("r_task", "c_coll", "c_risk", "variance", "reward"):
        assert key in info
    assert info["variance"] == 0.09
    assert math.isclose(reward, info["r_task"] - 0.5 * info["speed"] ** 2 * math.tanh(0.3))


def test_vec_wrapper_scores_all_envs_in_one_batched_call():
    from stable_baselines3.common.vec_env import DummyVecEnv

    est = ConstantVariance(0.04)
    venv = RiskAwareVecReward(DummyVecEnv([lambda: make_env("oval"), lambda: make_env("track"), lambda: make_env("oval")]),
                              RewardCoefficients(1.0, 0.1, 0.2), est)
    venv.seed(0)
    venv.reset()
    for _ in range(5):
        _, rewards, _, infos = venv.step(np.tile([0.3, 0.0], (3, 1)).astype(np.float32))
        for r, info in zip(rewards, infos):
            assert math.isclose(r, info["r_task"] - 0.1 * info["c_coll"] - 0.2 * info["speed"] ** 2 * math.tanh(0.2), rel_tol=1e-5)
    assert est.calls == 5 and est.batch_sizes == [3] * 5


def test_risk_needs_an_estimator():
    with pytest.raises(ValueError, match="variance estimator"):
        RiskAwareReward(make_env("oval"), RewardCoefficients(1.0, 0.1, 0.5), None)
