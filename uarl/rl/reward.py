"""The risk-aware reward (paper §III-B, *Reward and speed-dependent penalty*).

    R(s, a) = l_task * R_task(s) - l_coll * C_coll(s) - l_risk * C_risk(s)
    C_coll  = v_impact^2 * 1[collision]
    C_risk  = v^2 * g(s)

``R_task`` is the scenario's waypoint reward (waypoints on the lane centre reached this
step, ``info["waypoints"]``); ``v_impact`` the ego speed at the collision (m/s); ``v`` the
ego speed; ``g`` the risk factor of a risk estimator (``uarl.risk.estimators``): the paper's is
``tanh(sqrt(Var))`` with Var the IL network's MC-dropout variance on the current image.

Two wrappers share one formula (``reward_terms``):

* ``RiskAwareReward`` (a ``gymnasium.Wrapper``) for one environment;
* ``RiskAwareVecReward`` (a stable-baselines3 ``VecEnvWrapper``) for parallel
  environments: the risk of all environments' images is one batched estimator call per
  step, not one per environment.

Each term goes into ``info`` every step: ``r_task``, ``c_coll``, ``c_risk``, ``g``,
``signal`` (the estimator's raw signal, NaN without an estimator) and ``reward``; and, as
safe-RL libraries expect, ``cost`` (the collision cost ``v_impact^2 1[collision]``) with the
risk cost ``cost_risk`` (``v^2 g``) separately.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from pydantic import BaseModel, ConfigDict
from stable_baselines3.common.vec_env import VecEnvWrapper

from uarl.config import Condition, RewardConfig
from uarl.numbers import NonNegReal
from uarl.rl.schedule import scored


class RewardCoefficients(BaseModel):
    """l_task, l_coll, l_risk: finite numbers >= 0 (numpy numbers welcome, booleans not); the defaults are the
    configuration's (``uarl.config.RewardConfig``, ``Condition.l_risk``): declared once."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    l_task: NonNegReal = RewardConfig.model_fields["l_task"].default
    l_coll: NonNegReal = RewardConfig.model_fields["l_coll"].default
    l_risk: NonNegReal = Condition.model_fields["l_risk"].default


def reward_terms(r_task: float, crashed: bool, impact_speed: float, speed: float, g: float, k: RewardCoefficients) -> dict[str, float]:
    """The paper's reward and its terms for one step (``g`` is ignored when ``l_risk`` is 0)."""
    c_coll = float(impact_speed) ** 2 if crashed else 0.0
    c_risk = 0.0
    if k.l_risk > 0:
        if not (math.isfinite(g) and g >= 0):
            raise ValueError(f"risk factor g={g!r}: must be finite and >= 0 (a NaN here would poison the reward)")
        c_risk = float(speed) ** 2 * float(g)
    reward = k.l_task * float(r_task) - k.l_coll * c_coll - k.l_risk * c_risk
    return {"r_task": float(r_task), "c_coll": c_coll, "c_risk": c_risk, "g": float(g), "reward": reward}


def _terms(info: dict, g: float, signal: float, k: RewardCoefficients) -> dict:
    terms = reward_terms(info["waypoints"], info["crashed"], info["impact_speed"], info["speed"], g, k)
    terms["signal"] = float(signal)
    # the safe-RL convention (Safety-Gymnasium, OmniSafe): the constraint cost beside the reward
    terms["cost"] = terms["c_coll"]
    terms["cost_risk"] = terms["c_risk"]
    return terms


def _check(coefficients: RewardCoefficients, estimator) -> None:
    if coefficients.l_risk > 0 and estimator is None:
        raise ValueError("l_risk > 0 needs a risk estimator (uarl.risk.estimators)")


class RiskAwareReward(gym.Wrapper):
    """The risk-aware reward for one ``uarl/Town-v0`` environment."""

    def __init__(self, env: gym.Env, coefficients: RewardCoefficients, estimator=None):
        super().__init__(env)
        _check(coefficients, estimator)
        self.k, self.estimator = coefficients, estimator

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        g, signal = (np.nan, np.nan)
        if self.estimator is not None:
            out = self.estimator(obs["image"][None], [info])
            g, signal = float(out.g[0]), float(out.signal[0])
        info.update(_terms(info, g, signal, self.k))
        return obs, info["reward"], terminated, truncated, info


class RiskAwareVecReward(VecEnvWrapper):
    """The risk-aware reward over a stable-baselines3 VecEnv of ``uarl/Town-v0``.

    The risk of the n environments' current images is one estimator call of batch n.
    With auto-reset, the image of a finished episode is ``info["terminal_observation"]``:
    that is the state the reward refers to, so it is the one scored.

    ``every`` = k > 1 evaluates the estimator on an environment's state only every k-th
    step of its episode (its first step and its last, the collision frame, always), and
    holds the last value in between: ~k times fewer risk forwards (``run.risk_every``).
    ``aligned`` (``run.risk_schedule: aligned``): every k-th step of the *vector* env instead of
    each episode's, so that the environments are scored together in one batched forward (their
    episodes' first and last steps still always); without it the schedules drift apart and most
    forwards run at batch 1.
    """

    RESUME_STATE = ("_t", "_t_ep", "_g", "_signal")
    """What a checkpoint keeps (``uarl.rl.resume``): the schedule's clocks and the values held."""

    def __init__(self, venv, coefficients: RewardCoefficients, estimator=None, every: int = 1, aligned: bool = False):
        super().__init__(venv)
        _check(coefficients, estimator)
        if int(every) != every or every < 1:
            raise ValueError(f"every={every!r}: the risk estimator runs every k-th step, k an integer >= 1")
        self.k, self.estimator, self.every, self.aligned = coefficients, estimator, int(every), bool(aligned)
        self._t = 0  # vector steps so far (the aligned schedule's clock)
        n = venv.num_envs
        self._t_ep = np.zeros(n, dtype=np.int64)  # the index in its episode of env i's next step
        self._g, self._signal = np.full(n, np.nan), np.full(n, np.nan)

    def reset(self):
        self._t_ep[:] = 0
        return self.venv.reset()

    def step_wait(self):
        obs, _, dones, infos = self.venv.step_wait()
        n = len(infos)
        self._t += 1
        if self.estimator is not None:
            due = np.flatnonzero(scored(self._t_ep, dones, self.every, self._t if self.aligned else None)).tolist()
            if due:
                images = np.stack(
                    [infos[i]["terminal_observation"]["image"] if dones[i] and "terminal_observation" in infos[i] else obs["image"][i]
                     for i in due]
                )
                out = self.estimator(images, [infos[i] for i in due])
                self._g[due] = np.asarray(out.g, dtype=np.float64)
                self._signal[due] = np.asarray(out.signal, dtype=np.float64)
        self._t_ep += 1
        self._t_ep[np.asarray(dones, dtype=bool)] = 0
        g, signal = self._g.copy(), self._signal.copy()
        rewards = np.zeros(n, dtype=np.float32)
        for i, info in enumerate(infos):
            info.update(_terms(info, g[i], signal[i], self.k))
            rewards[i] = info["reward"]
        return obs, rewards, dones, infos
