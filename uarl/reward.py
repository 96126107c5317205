"""The risk-aware reward (paper §III-B, *Reward and speed-dependent penalty*).

    R(s, a) = l_task * R_task(s) - l_coll * C_coll(s) - l_risk * C_risk(s)
    C_coll  = v_impact^2 * 1[collision]
    C_risk  = v^2 * tanh(sqrt(Var(f_theta(s))))

``R_task`` is the scenario's waypoint reward (waypoints on the lane centre reached this
step, ``info["waypoints"]``); ``v_impact`` the ego speed at the collision (m/s); ``v`` the
ego speed; ``Var`` the MC-dropout variance of the trained IL network on the current
camera image.

Two wrappers share one formula (``reward_terms``):

* ``RiskAwareReward`` (a ``gymnasium.Wrapper``) for one environment;
* ``RiskAwareVecReward`` (a stable-baselines3 ``VecEnvWrapper``) for parallel
  environments: the variance of all environments' images is computed in **one** batched
  MC-dropout forward per step, not once per environment.

Each term and Var go into ``info`` every step: ``r_task``, ``c_coll``, ``c_risk``,
``variance`` and ``reward``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from uarl.uncertainty import MCConfig, mc_predict


@dataclass(frozen=True)
class RewardCoefficients:
    l_task: float = 1.0
    l_coll: float = 0.1
    l_risk: float = 0.0

    def __post_init__(self) -> None:
        for name in ("l_task", "l_coll", "l_risk"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}={v!r}: reward coefficients must be finite and >= 0")


def reward_terms(r_task: float, crashed: bool, impact_speed: float, speed: float, variance: float, k: RewardCoefficients) -> dict[str, float]:
    """The paper's reward and its terms for one step."""
    c_coll = float(impact_speed) ** 2 if crashed else 0.0
    c_risk = float(speed) ** 2 * math.tanh(math.sqrt(max(float(variance), 0.0))) if k.l_risk > 0 else 0.0
    reward = k.l_task * float(r_task) - k.l_coll * c_coll - k.l_risk * c_risk
    return {"r_task": float(r_task), "c_coll": c_coll, "c_risk": c_risk, "variance": float(variance), "reward": reward}


class VarianceEstimator:
    """Images (B, 3, H, W) uint8 -> MC-dropout variance (B,), in one batched forward."""

    def __init__(self, model, cfg: MCConfig) -> None:
        self.model, self.cfg = model, cfg

    def __call__(self, images: np.ndarray) -> np.ndarray:
        _, var = mc_predict(self.model, images, self.cfg, batch_size=max(len(images), 1))
        return var


class RiskAwareReward(gym.Wrapper):
    """The risk-aware reward for one ``uarl/Town-v0`` environment."""

    def __init__(self, env: gym.Env, coefficients: RewardCoefficients, estimator: VarianceEstimator | None = None):
        super().__init__(env)
        if coefficients.l_risk > 0 and estimator is None:
            raise ValueError("l_risk > 0 needs a variance estimator (the trained IL network)")
        self.k, self.estimator = coefficients, estimator

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        var = float(self.estimator(obs["image"][None])[0]) if self.estimator is not None else float("nan")
        terms = reward_terms(info["waypoints"], info["crashed"], info["impact_speed"], info["speed"], var, self.k)
        info.update(terms)
        return obs, terms["reward"], terminated, truncated, info


class RiskAwareVecReward(VecEnvWrapper):
    """The risk-aware reward over a stable-baselines3 VecEnv of ``uarl/Town-v0``.

    The variance of the n environments' current images is one MC-dropout call of batch n.
    With auto-reset, the image of a finished episode is ``info["terminal_observation"]``:
    that is the state the reward refers to, so it is the one scored.
    """

    def __init__(self, venv, coefficients: RewardCoefficients, estimator: VarianceEstimator | None = None):
        super().__init__(venv)
        if coefficients.l_risk > 0 and estimator is None:
            raise ValueError("l_risk > 0 needs a variance estimator (the trained IL network)")
        self.k, self.estimator = coefficients, estimator

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, _, dones, infos = self.venv.step_wait()
        if self.estimator is not None:
            images = np.stack(
                [info["terminal_observation"]["image"] if done and "terminal_observation" in info else obs["image"][i]
                 for i, (done, info) in enumerate(zip(dones, infos))]
            )
            variances = self.estimator(images)
        else:
            variances = np.full(len(infos), np.nan)
        rewards = np.zeros(len(infos), dtype=np.float32)
        for i, info in enumerate(infos):
            terms = reward_terms(info["waypoints"], info["crashed"], info["impact_speed"], info["speed"], variances[i], self.k)
            info.update(terms)
            rewards[i] = terms["reward"]
        return obs, rewards, dones, infos
