"""When the risk estimator scores a state (``run.risk_every``, ``run.risk_schedule``): one pure function that the
reward (``uarl.rl.reward.RiskAwareVecReward``, step by step) and the log reader (``uarl.rl.logs``, a whole
episode at once) both call, so that what a run computed and what its logs say it computed cannot drift apart."""

from __future__ import annotations

import numpy as np


def scored(t, last, every: int, vector_step=None) -> np.ndarray:
    """Which steps are scored: an episode's first and last step, and every ``every``-th step of the episode (``t``,
    the step's index in its episode, from 0) or, with the aligned schedule, of the vector env (``vector_step``,
    the vector env's step count from 1); the others hold the last value. Arrays (or scalars) of equal shape."""
    t = np.asarray(t)
    clock = (t % int(every) == 0) if vector_step is None else (np.asarray(vector_step) % int(every) == 0) | (t == 0)
    return clock | np.asarray(last, dtype=bool)
