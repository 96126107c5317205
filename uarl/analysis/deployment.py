"""The final policies at deployment: the fixed evaluation episodes per seed and map, and the competence
gate per run (every run listed; none dropped)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from uarl.analysis import stats



DEPLOY_METRICS = ("limit_rate", "off_road_rate", "collision_rate", "collisions_per_km", "damage_per_km",
                  "distance_per_episode", "mean_speed")


def deployment(evals: pd.DataFrame, train_maps, gate: float) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(per run and map, per condition and map) tables of the final policies on the fixed evaluation
    episodes; ``evals`` is every run's ``evaluation.csv`` with ``condition`` and ``seed`` columns.
    The per-run table carries ``passes_gate`` (limit rate >= ``gate`` on every training map)."""
    e = evals.copy()
    e["impact2"] = np.where(e["collision"].astype(bool), e["impact_speed"].astype(float).fillna(0.0) ** 2, 0.0)
    g = e.groupby(["condition", "seed", "map"], observed=True)
    per = g.agg(episodes=("episode", "size"), limit_rate=("limit", "mean"), off_road_rate=("off_road", "mean"),
                collision_rate=("collision", "mean"), collisions=("collision", "sum"), damage=("impact2", "sum"),
                km=("distance", lambda d: d.sum() / 1000.0), distance_per_episode=("distance", "mean"),
                mean_speed=("mean_speed", "mean")).reset_index()
    per["collisions_per_km"] = per["collisions"] / per["km"]
    per["damage_per_km"] = per["damage"] / per["km"]
    worst = per[per["map"].isin(list(train_maps))].groupby(["condition", "seed"])["limit_rate"].min()
    per["passes_gate"] = [bool(worst.get((c, s), 0.0) >= gate) for c, s in zip(per["condition"], per["seed"])]
    rows = []
    for (c, mp), d in per.groupby(["condition", "map"], observed=True, sort=False):
        row = {"condition": c, "map": mp, "seeds": d["seed"].nunique(), "episodes": int(d["episodes"].sum()),
               "runs_passing_gate": int(d.drop_duplicates("seed")["passes_gate"].sum())}
        for m in DEPLOY_METRICS:
            v = d[m].to_numpy(float)
            v = v[np.isfinite(v)]
            row[m] = float(v.mean()) if len(v) else math.nan
            if len(v) >= 2:
                lo, hi = stats.t_interval(v)
                if m.endswith("_rate"):  # a share: its interval within [0, 1]
                    lo, hi = max(lo, 0.0), min(hi, 1.0)
                row[f"{m}_ci_low"], row[f"{m}_ci_high"] = lo, hi
        rows.append(row)
    return per, pd.DataFrame(rows)
