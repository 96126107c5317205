"""The claims ledger: every claim of the paper -> this study's number (with its CI where one
exists) -> a verdict -> the artifact it comes from (``figures/claims.md``).

Verdicts: *reproduced* (the same direction, and the interval excludes the null where one is
tested), *not reproduced* (no effect distinguishable from the null, or the pattern absent),
*contradicted* (an interval that excludes the null on the other side), *not comparable* (the
quantity is defined differently here, e.g. another simulator's units); every row says why.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from uarl.analysis import paper



def _fmt_ci(v, lo, hi, pct: bool = False) -> str:
    if pct:
        return f"{v:+.1%} [{lo:+.1%}, {hi:+.1%}]" if np.isfinite(lo) else f"{v:+.1%} (no CI)"
    return f"{v:.3g} [{lo:.3g}, {hi:.3g}]" if np.isfinite(lo) else f"{v:.3g} (no CI)"


def _direction_verdict(change, lo, hi, want_negative: bool = True, effect: float | None = None) -> str:
    """Reproduced / contradicted / not reproduced by the interval's side of 0; with the paper's
    ``effect`` given, a null also says whether the interval excludes that effect."""
    if not np.isfinite(lo):
        return "not reproduced (too few seeds for an interval)"
    if (hi < 0) if want_negative else (lo > 0):
        return "reproduced"
    if (lo > 0) if want_negative else (hi < 0):
        return "contradicted"
    if effect is None:
        return "not reproduced (the interval includes no change)"
    if lo <= effect <= hi:
        return f"not reproduced (inconclusive: the interval includes both no change and the paper's {effect:+.2%})"
    return f"not reproduced (the interval includes no change and excludes the paper's {effect:+.2%})"


def table1_claims(table1: pd.DataFrame, source: str) -> list[dict]:
    t = table1.sort_values("p_dropout")
    nll = t["NLL_paper_formula"].to_numpy(float)
    mse = t["MSE"].to_numpy(float)
    rows = [{
        "claim": "Table I: NLL falls as the dropout rate rises (7085 -> 516.8 -> 190.6 at p = 0.2 / 0.3 / 0.4)",
        "ours": " -> ".join(f"{v:.3g}" for v in nll) + " (the paper's NLL formula; one network, no CI)",
        "verdict": ("reproduced (trend); values not comparable" if np.all(np.diff(nll) < 0) else "not reproduced"),
        "why": "same trend; the magnitudes depend on the steering scale and the simulator, not comparable across them",
        "source": source,
    }, {
        "claim": "Table I: MSE and L1 rise with the dropout rate (MSE 0.16 -> 0.235 -> 0.327)",
        "ours": "MSE " + " -> ".join(f"{v:.3g}" for v in mse) + "; L1 " + " -> ".join(f"{v:.3g}" for v in t["L1"]),
        "verdict": "reproduced (trend)" if np.all(np.diff(mse) > 0) else "not reproduced",
        "why": "MSE of the MC mean per configuration on the held-out map" + ("" if np.all(np.diff(mse) > 0) else
                                                                             ": not monotone in p here"),
        "source": source,
    }]
    return rows


def il_claims(il_metrics: pd.DataFrame, source: str) -> list[dict]:
    m = il_metrics.set_index("metric")["ours"]
    return [{
        "claim": f"IL: MSE ~ {paper.IL['val']['MSE']} on validation (RMSE 0.245), {paper.IL['eval']['MSE']} on evaluation (RMSE 0.399)",
        "ours": f"validation {m['MSE (val)']:.4f} (RMSE {m['RMSE (val)']:.3f}), held-out map {m['MSE (eval)']:.4f} (RMSE {m['RMSE (eval)']:.3f})",
        "verdict": "not comparable",
        "why": "other simulator, steering range and held-out map; the validation error is of the same order",
        "source": source,
    }]


def imbalance_claim(counts: pd.DataFrame, source: str) -> dict:
    row = counts[counts["map"] == "all"].iloc[0]
    return {
        "claim": "Fig. 2: the expert's steering histogram is dominated by driving straight; balancing (T = 0.05, p = 0.4) flattens it",
        "ours": f"straight (|steer| <= 0.05) {row['straight_fraction']:.1%} of {int(row['samples']):,} samples before, "
                f"{row['kept_straight_fraction']:.1%} of {int(row['kept']):,} after",
        "verdict": "reproduced" if row["straight_fraction"] > row["kept_straight_fraction"] else "not reproduced",
        "why": "the straight bin is the largest before balancing and shrinks after (figures/fig2_steering_distribution.png)",
        "source": source,
    }


def headline_claims(comparisons: pd.DataFrame, treatment: str, constant: str | None, source: str) -> list[dict]:
    rows = []
    c = comparisons[(comparisons["metric"] == "mean_collision_speed") & (comparisons["window"] == "all")
                    & (comparisons["treatment"] == treatment)]
    for control, label in (("baseline", "the same DDPG without the risk term"), (constant, "a speed penalty with no information (constant g)")):
        if control is None:
            continue
        r = c[c["control"] == control]
        if not len(r):
            continue
        r = r.iloc[0]
        v = _direction_verdict(r["relative_change"], r["relative_ci_low"], r["relative_ci_high"],
                               effect=paper.HEADLINE["change"])
        rows.append({
            "claim": f"Headline: mean collision speed falls by 7.64% (2.092 -> 1.932 m/s) against {label}"
                     + (" (the paper ran no such control)" if control == constant else ""),
            "ours": f"{r['mean_control']:.3g} -> {r['mean_treatment']:.3g} m/s: "
                    + _fmt_ci(r["relative_change"], r["relative_ci_low"], r["relative_ci_high"], pct=True)
                    + f", paired permutation p = {r['p_permutation']:.3g}, {int(r['pairs'])} paired seeds",
            "verdict": v,
            "why": "per-seed means, paired by seed, bootstrap 95% CI over seeds",
            "source": source,
        })
    return rows


def frontier_claim(front: pd.DataFrame, treatment: str, source: str, placebo: str | None = None) -> dict:
    """The paper's implied claim that the effect is the uncertainty information's: the
    treatment's collision damage per km below the pure speed penalty's curve at its mean speed,
    under both interpolations (the verdict follows the less favourable), set beside a placebo's
    (e.g. ``untrained``) residual, which should be ~0 if the curve is right."""
    f = front[(front["x"] == "mean_speed") & (front["y"] == "damage_per_km") & (front["window"] == "all")]
    row = {"claim": "Implied: the risk term works through the uncertainty information, not by slowing down "
                    "(less collision damage than a speed penalty driving as fast; the paper ran no such control)",
           "why": "damage per km minus the pure speed penalty's curve (baseline + constant doses, through their means, "
                  "linear and log interpolation) at the treatment's mean speed; paired bootstrap over seeds; the verdict "
                  "takes the less favourable curve",
           "source": source}
    t = f[f["treatment"] == treatment]
    t = t[np.isfinite(t["residual"])]
    if not len(t):
        return {**row, "ours": f"{treatment}'s mean speed outside the speed penalty's range, or too few seeds",
                "verdict": "not reproduced (no matched comparison)"}

    def fmt(r):
        return (f"{r['curve']}: {r['y_treatment']:.3g} vs {r['y_curve']:.3g} "
                + _fmt_ci(r["relative_residual"], r["relative_ci_low"], r["relative_ci_high"], pct=True))

    worst = t.loc[t["relative_ci_high"].idxmax()] if t["relative_ci_high"].notna().any() else t.iloc[0]
    ours = (f"sum v^2 per km at {worst['x_treatment']:.2f} m/s, {int(worst['seeds'])} paired seeds; "
            + "; ".join(fmt(r) for _, r in t.iterrows()))
    verdict = _direction_verdict(worst["relative_residual"], worst["relative_ci_low"], worst["relative_ci_high"])
    if placebo:
        p = f[(f["treatment"] == placebo) & np.isfinite(f["residual"])]
        if len(p):
            ours += f"; placebo {placebo}: " + "; ".join(fmt(r) for _, r in p.iterrows())
            # a placebo below the curve as well: the curve (or any state-dependent penalty), not the information
            if verdict == "reproduced" and (p["relative_ci_high"] < 0).any():
                verdict = f"not reproduced (the {placebo} placebo sits below the curve too)"
    return {**row, "ours": ours, "verdict": verdict}


def speed_share_claim(collisions: pd.DataFrame, treatment: str, control: str, source: str, n_boot: int = 10_000,
                      seed: int = 0) -> dict:
    """"Fewer 3-5 m/s and more 0-2 m/s collisions": per-seed shares, paired differences."""
    from uarl.analysis.study import paired_comparison

    def shares(cond):
        c = collisions[collisions["condition"] == cond]
        g = c.groupby("seed")["speed"]
        return g.apply(lambda s: ((s >= 3) & (s < 5)).mean()), g.apply(lambda s: (s < 2).mean())

    (t35, t02), (c35, c02) = shares(treatment), shares(control)
    hi = paired_comparison(t35, c35, True, n_boot, seed)
    lo = paired_comparison(t02, c02, False, n_boot, seed)
    ok_hi = hi["difference_ci_high"] < 0
    ok_lo = lo["difference_ci_low"] > 0
    verdict = ("reproduced" if ok_hi and ok_lo else "contradicted" if (hi["difference_ci_low"] > 0 or lo["difference_ci_high"] < 0)
               else "not reproduced (intervals include no change)") if np.isfinite(hi["difference_ci_low"]) else "not reproduced (too few seeds)"
    return {
        "claim": "Fig. 4: fewer collisions at 3-5 m/s and more at 0-2 m/s than the baseline",
        "ours": f"share at 3-5 m/s {hi['mean_control']:.1%} -> {hi['mean_treatment']:.1%} (difference "
                f"{_fmt_ci(hi['difference'], hi['difference_ci_low'], hi['difference_ci_high'])}); at 0-2 m/s "
                f"{lo['mean_control']:.1%} -> {lo['mean_treatment']:.1%} ({_fmt_ci(lo['difference'], lo['difference_ci_low'], lo['difference_ci_high'])})",
        "verdict": verdict,
        "why": f"{treatment} vs {control}, per-seed shares of collisions, paired; our speeds are this simulator's (collisions happen faster here)",
        "source": source,
    }


def variance_rise_claim(steps: pd.DataFrame, condition: str, source: str, horizon: int = 25, n_boot: int = 10_000,
                        seed: int = 0) -> dict:
    """"Variance rises as the agent heads for the obstacle" (Fig. 5): in every episode of ``condition``
    that ends in a collision after >= horizon steps, the mean raw signal in the last 5 steps minus
    that of steps horizon..horizon-5 before the collision; averaged per seed; CI over seeds."""
    from uarl.analysis.study import bootstrap_ci

    s = steps[steps["condition"] == condition]
    ends = s[s["termination"] == "collision"][["seed", "episode", "t"]]
    per_seed = {}
    for (sd, ep, tend) in ends.itertuples(index=False):
        if tend < horizon:
            continue
        e = s[(s["seed"] == sd) & (s["episode"] == ep)].set_index("t")["signal"]
        late = e.loc[tend - 4:tend].mean()
        early = e.loc[tend - horizon:tend - horizon + 4].mean()
        if np.isfinite(late) and np.isfinite(early):
            per_seed.setdefault(sd, []).append(late - early)
    vals = np.array([np.mean(v) for v in per_seed.values()])
    n_ep = sum(len(v) for v in per_seed.values())
    if not len(vals):
        return {"claim": "Fig. 5: the variance rises as the agent heads for the obstacle", "ours": "no collision episode long enough",
                "verdict": "not reproduced (no data)", "why": "", "source": source}
    lo, hi = bootstrap_ci(vals, np.mean, n_boot, seed)
    verdict = "reproduced" if lo > 0 else "contradicted" if hi < 0 else "not reproduced (the interval includes no rise)"
    return {
        "claim": "Fig. 5: the variance rises as the agent heads for the obstacle",
        "ours": f"Var in the last 5 steps minus Var {horizon}-{horizon - 4} steps before the collision: {_fmt_ci(vals.mean(), lo, hi)} "
                f"({n_ep} collision episodes, {len(vals)} seeds of {condition})",
        "verdict": verdict,
        "why": "per-seed mean of the per-episode rise, bootstrap 95% CI over seeds (training episodes, steps.parquet)",
        "source": source,
    }


def low_variance_claim(steps: pd.DataFrame, condition: str, policy_signals: pd.DataFrame | None, source: str) -> dict:
    """"Low variance underestimates risk" (Fig. 6): the share of collision states whose Var is
    below the median Var of all states, and the signal's AUROC for a collision within 10 steps."""
    s = steps[(steps["condition"] == condition) & np.isfinite(steps["signal"])]
    med = float(s["signal"].median())
    crash = s[s["termination"] == "collision"]
    share = float((crash["signal"] < med).mean()) if len(crash) else np.nan
    auc = ""
    if policy_signals is not None:
        r = policy_signals[(policy_signals["subset"] == "all runs") & (policy_signals["signal"] == "mc_dropout")
                           & (policy_signals["outcome"] == "collision") & (policy_signals["k"] == 10)]
        if len(r):
            r = r.iloc[0]
            auc = f"; AUROC for a collision within 10 steps on the agents' own states {r['auroc']:.2f} [{r['auroc_lo']:.2f}, {r['auroc_hi']:.2f}]"
    return {
        "claim": "Fig. 6: in some high-risk states the variance is low, underestimating the risk",
        "ours": f"{share:.0%} of the {len(crash)} collision states of {condition} have a Var below the median Var of all its states{auc}",
        "verdict": "reproduced" if share > 0 else "not reproduced",
        "why": "a signal that ranked every collision state high would leave none below the median; the AUROC says how far from that it is",
        "source": source,
    }


def mark_interim(rows: list[dict], seeds: int, required: int, study_sources=("steps.parquet", "collisions.csv",
                 "figures/study_", "figures/risk_signal_policies")) -> list[dict]:
    """While the study has fewer seeds than the protocol asks for, every verdict that rests on
    its runs says so (the tables of 01-03 are complete and keep theirs)."""
    if seeds >= required:
        return rows
    out = []
    for r in rows:
        if any(s in str(r.get("source", "")) for s in study_sources):
            r = {**r, "verdict": f"interim ({seeds} of {required} seeds): {r['verdict']}"}
        out.append(r)
    return out


def write(rows: list[dict], directory: str | Path, name: str = "claims") -> list[Path]:
    from uarl import artifacts

    df = pd.DataFrame(rows, columns=["claim", "ours", "verdict", "why", "source"])
    df.index = np.arange(1, len(df) + 1)
    df.index.name = "#"
    return artifacts.write_table(df, directory, name)
