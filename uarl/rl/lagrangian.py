"""A constrained agent: the collision cost as a constraint with a budget, its weight a learned multiplier.

Safe-RL suites (OmniSafe, Safety-Gymnasium) treat the cost ``info["cost"]`` (here the collision damage
``v_impact^2 1[collision]``, ``uarl.rl.reward``) as a constraint: maximise the return subject to the expected
cost staying within a budget. The Lagrangian relaxation trains on ``R - lambda * cost`` and adapts ``lambda``
from how far the cost lies above the budget; the PID Lagrangian (Stooke, Achiam and Abbeel 2020) adds a
proportional and a derivative term to damp the plain (integral) update's oscillation:

    e_k      = damage per km of the last ``window`` finished episodes - budget
               (``relative``: that excess / budget, bounded to [-1, 1])
    I_k      = max(0, I_{k-1} + e_k)
    lambda_k = max(0, kp e_k + lr I_k + kd max(0, e_k - e_{k-1}))

updated after every finished episode. ``LagrangianPenalty`` is a vector-env wrapper above the risk-aware
reward, so it works with any algorithm of the registry. The multiplier is part of the run's state (a
checkpoint keeps it: ``RESUME_STATE``), and ``info["lagrange_multiplier"]`` carries it every step (each
finished episode's row in ``episodes.csv`` logs the value after its update). The logged ``reward`` stays the
paper's R; the agent learns from R - lambda * cost.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

MULTIPLIER = "lagrange_multiplier"


class LagrangianPenalty(VecEnvWrapper):
    RESUME_STATE = ("lam", "integral", "previous", "costs", "distances", "_cost", "updates")

    def __init__(self, venv, budget: float, lr: float, kp: float = 0.0, kd: float = 0.0, window: int = 20,
                 relative: bool = False) -> None:
        super().__init__(venv)
        if (not (np.isfinite(budget) and budget >= 0) or lr <= 0 or kp < 0 or kd < 0 or int(window) < 1
                or (relative and budget <= 0)):
            raise ValueError(f"budget={budget!r} (>= 0; > 0 when relative), lr={lr!r} (> 0), kp={kp!r}, kd={kd!r} (>= 0), "
                             f"window={window!r} (>= 1)")
        self.budget, self.lr, self.kp, self.kd, self.relative = float(budget), float(lr), float(kp), float(kd), bool(relative)
        self.lam, self.integral, self.previous, self.updates = 0.0, 0.0, 0.0, 0
        self.costs: deque = deque(maxlen=int(window))
        self.distances: deque = deque(maxlen=int(window))
        self._cost = np.zeros(venv.num_envs)

    def reset(self):
        self._cost[:] = 0.0
        return self.venv.reset()

    def excess(self) -> float:
        """The window's damage per km minus the budget (``relative``: over the budget, bounded to [-1, 1])."""
        km = max(sum(self.distances), 1e-6) / 1000.0
        e = sum(self.costs) / km - self.budget
        return float(np.clip(e / self.budget, -1.0, 1.0)) if self.relative else e

    def update(self) -> None:
        e = self.excess()
        self.integral = max(0.0, self.integral + e)
        self.lam = max(0.0, self.kp * e + self.lr * self.integral + self.kd * max(0.0, e - self.previous))
        self.previous = e
        self.updates += 1

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        rewards = np.asarray(rewards, dtype=np.float32).copy()
        for i, info in enumerate(infos):
            cost = float(info["cost"])
            rewards[i] -= self.lam * cost  # the multiplier the agent acted under
            self._cost[i] += cost
            if dones[i]:
                self.costs.append(self._cost[i])
                self.distances.append(max(float(info["distance"]), 0.0))
                self._cost[i] = 0.0
                self.update()
            info[MULTIPLIER] = self.lam
        return obs, rewards, dones, infos


def wrap(venv, cfg):
    """``venv`` under the constraint of ``cfg`` (an ``algo.lagrangian`` section), or as it is for None."""
    if cfg is None:
        return venv
    return LagrangianPenalty(venv, cfg.budget, cfg.lr, cfg.kp, cfg.kd, cfg.window, relative=cfg.error == "relative")
