"""The mechanism behind a null: how much a penalty's g carries beyond speed on the agent's own states.

The share of g's variance within speed strata, and g's AUROC for a collision within k steps, within
speed strata (an AUROC of 0.5 there: g says nothing that speed does not)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from uarl.analysis import stats



def collision_ahead(steps: pd.DataFrame, k: int) -> np.ndarray:
    """For every step: does its episode end in a collision within the next ``k`` steps (itself included)?
    The risk-signal study's label (``uarl.analysis.validity.add_labels``) on the training logs, whose last step of
    an episode carries its ending."""
    from uarl.analysis.validity import add_labels

    key = [c for c in ("condition", "seed", "env", "episode") if c in steps.columns]
    g = steps.groupby(key, observed=True, sort=False)
    rows = pd.DataFrame({"termination": g["termination"].transform("last").astype(str).to_numpy(),
                         "steps_to_end": (g["t"].transform("max") - steps["t"] + 1).to_numpy()})
    return add_labels(rows, [k])[f"collision_{k}"].to_numpy(bool)


def mechanism(steps: pd.DataFrame, conditions, ks=(10, 25), strata: int = 10) -> pd.DataFrame:
    """Per signal condition and seed: how much g carries beyond speed on its own states.

    ``g_var_within_speed``: the share of g's variance left within speed strata (deciles of the
    run's speed; 0: g is a function of speed); ``auroc_g_k{k}``: g's AUROC for a collision within k
    steps over all states; ``auroc_g_k{k}_at_speed``: the same within speed strata (a mean over the
    strata with both classes, weighted by their positives): 0.5 means g adds nothing to speed;
    ``auroc_speed_k{k}``: speed's own AUROC, for scale."""
    rows = []
    names = [c.name for c in conditions if c.risk is not None]
    keep = [c for c in ("condition", "seed", "env", "episode", "t", "g", "speed", "termination") if c in steps.columns]
    for (cond, seed), s in steps.loc[steps["condition"].isin(names), keep].groupby(["condition", "seed"], observed=True):
        s = s.reset_index(drop=True)
        g, v = s["g"].to_numpy(float), s["speed"].to_numpy(float)
        row = {"condition": cond, "seed": int(seed), "states": len(s), "mean_g": float(g.mean())}
        bins = pd.qcut(v, strata, labels=False, duplicates="drop") if np.unique(v).size > strata else np.zeros(len(v), int)
        total = g.var()
        within = pd.Series(g).groupby(bins).transform(lambda x: x - x.mean()).var() if total > 0 else math.nan
        row["g_var_within_speed"] = float(within / total) if total > 0 else math.nan
        for k in ks:
            lab = collision_ahead(s, k)
            row[f"positives_k{k}"] = int(lab.sum())
            row[f"auroc_g_k{k}"] = stats.auroc_ranks(lab, g)
            row[f"auroc_speed_k{k}"] = stats.auroc_ranks(lab, v)
            num = den = 0.0
            for b in np.unique(bins):
                m = bins == b
                a = stats.auroc_ranks(lab[m], g[m])
                if np.isfinite(a):
                    w = lab[m].sum()
                    num, den = num + w * a, den + w
            row[f"auroc_g_k{k}_at_speed"] = num / den if den else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def mechanism_summary(mech: pd.DataFrame) -> pd.DataFrame:
    """Per condition: mean over seeds of every mechanism column, with its t interval."""
    cols = [c for c in mech.columns if c.startswith(("auroc", "g_var", "mean_g"))]
    rows = []
    for cond, d in mech.groupby("condition", sort=False):
        row = {"condition": cond, "seeds": len(d)}
        for c in cols:
            v = d[c].to_numpy(float)
            v = v[np.isfinite(v)]
            row[c] = float(v.mean()) if len(v) else math.nan
            if len(v) >= 2:
                row[f"{c}_ci_low"], row[f"{c}_ci_high"] = stats.t_interval(v)
        rows.append(row)
    return pd.DataFrame(rows)
