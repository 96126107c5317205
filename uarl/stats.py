"""Statistics of the comparison: bootstrap confidence intervals that resample whole seeds."""

from __future__ import annotations

import numpy as np
import pandas as pd


def mean_collision_speed(collisions: pd.DataFrame) -> float:
    return float(collisions["speed"].mean()) if len(collisions) else float("nan")


def relative_change(treatment: float, baseline: float) -> float:
    return (treatment - baseline) / baseline if baseline else float("nan")


def seed_bootstrap_relative_change(
    collisions: pd.DataFrame,
    treatment: str,
    baseline: str,
    n_boot: int = 10_000,
    seed: int = 0,
    level: float = 0.95,
) -> dict[str, float]:
    """Relative change of mean collision speed, treatment vs baseline, with a bootstrap CI.

    Each bootstrap replicate draws the seeds of each condition with replacement (whole
    seeds: the collisions of one run are not independent of each other) and pools the
    collisions of the drawn runs.
    """
    groups = {}
    for cond in (treatment, baseline):
        c = collisions[collisions["condition"] == cond]
        groups[cond] = [g["speed"].to_numpy() for _, g in c.groupby("seed")]
    point = relative_change(mean_collision_speed(collisions[collisions["condition"] == treatment]),
                            mean_collision_speed(collisions[collisions["condition"] == baseline]))
    if any(len(v) == 0 for v in groups.values()):
        return {"relative_change": point, "ci_low": float("nan"), "ci_high": float("nan"), "n_boot": 0}
    rng = np.random.default_rng(seed)
    reps = np.empty(n_boot)
    for b in range(n_boot):
        means = {}
        for cond, runs in groups.items():
            pick = rng.integers(len(runs), size=len(runs))
            pooled = np.concatenate([runs[i] for i in pick])
            means[cond] = pooled.mean() if len(pooled) else np.nan
        reps[b] = relative_change(means[treatment], means[baseline])
    reps = reps[np.isfinite(reps)]
    alpha = (1 - level) / 2
    lo, hi = np.quantile(reps, [alpha, 1 - alpha]) if len(reps) else (np.nan, np.nan)
    return {"relative_change": point, "ci_low": float(lo), "ci_high": float(hi), "n_boot": int(len(reps))}


def headline_table(episodes: pd.DataFrame, collisions: pd.DataFrame, conditions) -> pd.DataFrame:
    """Per condition (in the given order): collisions, mean collision speed, collisions per km, mean speed and distance."""
    rows = {}
    for cond in conditions:
        ep = episodes[episodes["condition"] == cond]
        col = collisions[collisions["condition"] == cond]
        km = ep["distance"].clip(lower=0).sum() / 1000.0
        rows[cond] = {
            "seeds": ep["seed"].nunique(),
            "episodes": len(ep),
            "collisions": len(col),
            "mean_collision_speed": mean_collision_speed(col),
            "collisions_per_km": len(col) / km if km > 0 else float("nan"),
            "km_driven": km,
            "mean_speed": float(np.average(ep["mean_speed"], weights=ep["length"])),
            "mean_distance": float(ep["distance"].mean()),
        }
    return pd.DataFrame(rows).T
