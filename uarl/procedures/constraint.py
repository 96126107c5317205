"""RULE.md version 3: tuning the constrained agent's gains (``algo.lagrangian``, ``uarl.rl.lagrangian``).

A constrained run is measured on the episodes of the second half of its training (the multiplier has had the
first half to settle): its damage per km against its budget (the tracking error), its distance and its
multiplier. ``winner`` applies the rule to a round of ``uarl.procedures.tuning.summary``; ``curves`` draws a
round's damage per km, multiplier and distance against training transitions.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from uarl import artifacts

SETTLED = 0.5
"""RULE.md version 3 measures the constrained agent's damage per km on the episodes that end after this share
of its training transitions (the multiplier has had the first half to settle)."""


def damage_per_km(ep: pd.DataFrame) -> float:
    """The collision cost (``c_coll``, v_impact^2) of ``ep``'s episodes per km they drove (negative distance 0)."""
    return 1000 * ep["c_coll"].sum() / max(ep["distance"].clip(lower=0).sum(), 1e-9)


def summarise(ep: pd.DataFrame, total_steps: int, lagrangian: dict | None) -> dict:
    """RULE.md version 3's measures of one run: the second half's damage per km, distance and multiplier, and
    (for a constrained run) its tracking error |damage per km - budget| / budget."""
    half = ep[ep["end_step"] > SETTLED * total_steps]
    out = {"settled_cost_per_km": damage_per_km(half), "settled_distance": half["distance"].mean(),
           "budget": np.nan, "tracking_error": np.nan, "multiplier_settled": np.nan, "multiplier_final": np.nan,
           "gains": 0}
    if lagrangian is not None:
        budget = float(lagrangian["budget"])
        lam = half.get("lagrange_multiplier", pd.Series(dtype=float))
        out.update(budget=budget, tracking_error=abs(out["settled_cost_per_km"] - budget) / budget,
                   multiplier_settled=lam.mean(), multiplier_final=lam.iloc[-1] if len(lam) else np.nan,
                   gains=sum(float(lagrangian.get(k, 0.0)) > 0 for k in ("lr", "kp", "kd")))
    return out


TIE = 0.10
"""RULE.md version 3: tracking scores within this of the best count as tied."""
TRACKS = 0.5
"""RULE.md version 3: a score above this does not track the budget."""


def winner(table: pd.DataFrame, round_name: str) -> dict:
    """``RULE.md`` version 3 applied to one round of ``summary()``: among the constrained configurations (a
    budget) with >= 3 seeds, the lowest tracking score; within ``TIE`` of it, in turn: the higher
    settled distance, the higher version-2 score, the fewer non-zero gains. Returns the winning row with
    ``tied`` and ``tracks`` (its score <= ``TRACKS``)."""
    t = table[(table["round"] == round_name) & (table["seeds"] >= 3) & table["budget"].notna()].copy()
    if t.empty:
        raise ValueError(f"round {round_name!r}: no constrained configuration (algo.lagrangian) with at least 3 recorded seeds")
    best = t["tracking_error"].min()
    tied = t[t["tracking_error"] <= best + TIE].copy()
    tied["_distance"] = -tied["settled_distance"]
    tied["_score"] = -tied.get("score", pd.Series(np.nan, index=tied.index)).fillna(-np.inf)
    tied["_gains"] = tied.get("gains", pd.Series(1, index=tied.index))
    tied = tied.sort_values(["_distance", "_score", "_gains"], kind="stable")
    row = tied.iloc[0].drop(labels=["_distance", "_score", "_gains"]).to_dict()
    row["tied"] = [c for c in tied["config"] if c != row["config"]]
    row["tracks"] = bool(row["tracking_error"] <= TRACKS)
    return row


def curves(runs: pd.DataFrame, runs_dir: Path, round_name: str, out: Path, bin_steps: int = 5000) -> Path:
    """A constrained round's learning curves against training transitions, mean over seeds per configuration:
    damage per km (each bin's collision cost per km driven, with the budget), the multiplier, distance per episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if runs.empty:
        raise ValueError(f"round {round_name!r}: no recorded run")
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    budgets = set()
    for cfg, g in runs.groupby("config", sort=False):
        per_run = []
        for _, r in g.iterrows():
            ep = pd.read_csv(runs_dir / r["run"] / "episodes.csv")
            lag = artifacts.read_json(runs_dir / r["run"] / "manifest.json")["params"]["ddpg"].get("lagrangian")
            if lag is not None:
                budgets.add(float(lag["budget"]))
            b = (ep["end_step"] // bin_steps) * bin_steps + bin_steps / 2
            grouped = ep.assign(distance=ep["distance"].clip(lower=0)).groupby(b)
            per_run.append(pd.DataFrame({"damage": 1000 * grouped["c_coll"].sum() / grouped["distance"].sum().clip(lower=1e-9),
                                        "multiplier": grouped["lagrange_multiplier"].mean() if "lagrange_multiplier" in ep else 0.0,
                                        "distance": ep.groupby(b)["distance"].mean()}))
        c = pd.concat(per_run).groupby(level=0).mean()
        label = f"{cfg} ({len(g)} seeds)"
        for ax, col in zip(axes, ("damage", "multiplier", "distance")):
            ax.plot(c.index, c[col], label=label)
    for budget in sorted(budgets):
        axes[0].axhline(budget, color="k", ls="--", lw=1, label=f"budget {budget:g}")
    axes[0].set(xlabel="transitions", ylabel="collision damage per km (v^2 per km)", title="Damage per km (with exploration)", yscale="log")
    axes[1].set(xlabel="transitions", ylabel="Lagrange multiplier (mean over the bin's episodes)", title="Multiplier")
    axes[2].set(xlabel="transitions", ylabel="distance per episode (m)", title="Progress")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Round {round_name}: the constrained agent's gains (every recorded run; mean over seeds, bins of {bin_steps})")
    artifacts.write_figure(fig, out)
    return out


COLUMNS = ["config", "seeds", "budget", "tracking_error", "settled_cost_per_km", "settled_distance", "multiplier_settled",
           "score", "gains"]
"""What a constrained round's report shows per configuration (and, without ``seeds`` and ``score``, per run)."""


def report(table: pd.DataFrame, per_run: pd.DataFrame, round_name: str, out: Path) -> str:
    """``<round>.md``: RULE.md version 3's verdict on a round, its configurations and its runs (``summary()``'s
    tables); returns the verdict line."""
    t = table[table["round"] == round_name]
    r = per_run[per_run["round"] == round_name]
    w = winner(table, round_name)
    verdict = (f"RULE.md version 3 picks `{w['config']}`: tracking score {w['tracking_error']:.2f} (mean |damage per km - "
               f"budget| / budget over its seeds; {'tracks' if w['tracks'] else 'does NOT track'} the budget, limit "
               f"{TRACKS}); tied within {TIE}: {', '.join(w['tied']) or 'none'}")
    text = (f"# Round {round_name}: the constrained agent's gains (written by python -m uarl.procedures.tuning summary)\n\n"
            f"{verdict}\n\nSecond half of training (episodes ending after {SETTLED:.0%} of the transitions); `score` is "
            f"version 2's evaluation score (reported, selects nothing here).\n\n"
            + artifacts.markdown_table(t[[c for c in COLUMNS if c in t]].set_index("config"), floatfmt=".3g")
            + "\n\nPer run:\n\n"
            + artifacts.markdown_table(r[[c for c in ["config", "seed", *COLUMNS[2:7], "multiplier_final"] if c in r]]
                                       .set_index(["config", "seed"]), floatfmt=".3g") + "\n")
    with artifacts.atomic_path(out) as tmp:
        tmp.write_text(text)
    return verdict
