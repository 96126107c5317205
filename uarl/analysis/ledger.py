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

from uarl import artifacts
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
    from uarl.analysis.effects import paired_comparison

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
    from uarl.analysis.effects import bootstrap_ci

    s = steps[steps["condition"] == condition]
    per_seed = _episode_rise(s, s[s["termination"] == "collision"][["seed", "episode", "t"]], "signal", horizon)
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


STUDY_SOURCES = ("steps.parquet", "collisions.csv", "figures/study_", "figures/risk_signal_policies")
"""Claims whose source is the study's runs (the tables of 01-03 are complete and keep their verdicts)."""


def mark(rows: list[dict], prefix: str, study_sources=STUDY_SOURCES) -> list[dict]:
    """Every verdict that rests on the study's runs prefixed with ``prefix`` (e.g. why it is not final)."""
    return [{**r, "verdict": f"{prefix}: {r['verdict']}"} if any(s in str(r.get("source", "")) for s in study_sources) else r
            for r in rows]


def mark_not_final(rows: list[dict], why: str) -> list[dict]:
    """The analysis is not the registered one (``uarl.analysis.prereg.protocol_state``): its verdicts say so."""
    return mark(rows, "NOT FINAL (not the registered protocol)")


def mark_short(rows: list[dict], have: dict, required: dict) -> list[dict]:
    """While any condition has fewer recorded seeds than the protocol names (a record missing, a study in
    progress), every verdict that rests on the runs says which."""
    short = [f"{c} {have.get(c, 0)} of {n}" for c, n in required.items() if have.get(c, 0) < n]
    return mark(rows, f"interim ({', '.join(short)} seeds)") if short else rows


def write(rows: list[dict], directory: str | Path, name: str = "claims") -> list[Path]:
    df = pd.DataFrame(rows, columns=["claim", "ours", "verdict", "why", "source"])
    df.index = np.arange(1, len(df) + 1)
    df.index.name = "#"
    return artifacts.write_table(df, directory, name)


# --------------------------------------------------------------------------------------
# The registered ledger (results.protocol: registered): its corrections of the first study
# --------------------------------------------------------------------------------------
def _cons(p: dict) -> str:
    lo, hi = p["conservative"]
    return f"{p['change']:+.1%} [{lo:+.1%}, {hi:+.1%}] (conservative: t union BCa)"


def imbalance_by_construction_claim(counts: pd.DataFrame, source: str) -> dict:
    """Claim 4 is true by construction of the balancing: said so, not scored as a finding."""
    row = imbalance_claim(counts, source)
    by_construction = row["verdict"] == "reproduced"
    return {**row, "verdict": "true by construction" if by_construction else row["verdict"],
            "why": "balancing drops |steer| <= T samples with probability 1 - p, so the straight share falls by construction; "
                   "that the raw histogram is dominated by driving straight is the only empirical part"}


def registered_headline_claims(primary_constant: dict | None, primary_baseline: dict | None, constant_vs_baseline: dict | None,
                     source: str, effect: float = paper.HEADLINE["change"]) -> list[dict]:
    """Claims 5 and 6 from the pre-registered comparisons (``edition.primary``): verdicts on the
    conservative interval, equivalence by TOST, and claim 5 read beside what the information-free
    constant alone does against the baseline."""
    rows = []
    for p, label in ((primary_baseline, "the same DDPG without the risk term"),
                     (primary_constant, "a speed penalty with no information (constant g)")):
        if p and "error" in p:
            rows.append({"claim": f"Headline: mean collision speed falls by 7.64% (2.092 -> 1.932 m/s) against {label}",
                         "ours": p["error"], "verdict": "not reproduced (too few seeds)", "why": "", "source": source})
    if primary_baseline and "error" not in primary_baseline:
        p = primary_baseline
        lo, hi = p["conservative"]
        verdict = _direction_verdict(p["change"], lo, hi, effect=effect)
        ours = (f"{p['mean_control']:.3g} -> {p['mean_treatment']:.3g} m/s: {_cons(p)}, {p['pairs']} paired seeds")
        why = "per-seed means, paired by seed; the verdict on the conservative interval"
        if constant_vs_baseline and "error" not in constant_vs_baseline and verdict == "reproduced":
            c = constant_vs_baseline
            ours += f"; the information-free constant alone: {_cons(c)}"
            if c["conservative"][1] < 0:
                verdict = "direction only (a speed penalty with no information does as much or more)"
                why += "; the constant of the same l_risk lowers it too, so the direction says nothing about the signal"
        rows.append({"claim": "Headline: mean collision speed falls by 7.64% (2.092 -> 1.932 m/s) against the same DDPG "
                              "without the risk term", "ours": ours, "verdict": verdict, "why": why, "source": source})
    if primary_constant and "error" not in primary_constant:
        p = primary_constant
        eq = p["tost"]
        if p["superiority"] == "lower":
            verdict = "reproduced"
        elif p["superiority"] == "higher":
            verdict = "contradicted"
        elif eq["equivalent"]:
            verdict = f"not reproduced (equivalent to no change within ±{eq['margin']:.2%}, TOST p = {eq['p']:.3g})"
        elif p["excludes_paper_effect"]:
            verdict = f"not reproduced (the interval includes no change and excludes the paper's {effect:+.2%}; equivalence not shown)"
        else:
            verdict = f"inconclusive (the interval includes both no change and the paper's {effect:+.2%})"
        rows.append({"claim": "Headline: mean collision speed falls by 7.64% (2.092 -> 1.932 m/s) against a speed penalty "
                              "with no information (constant g, the dose matched on the agents' own states; the paper ran no "
                              "such control)",
                     "ours": f"{p['mean_control']:.3g} -> {p['mean_treatment']:.3g} m/s: {_cons(p)}; TOST at "
                             f"±{eq['margin']:.2%} p = {eq['p']:.3g}; {p['pairs']} paired seeds, resolution ±{p['resolution']:.1%}",
                     "verdict": verdict,
                     "why": "the pre-registered primary comparison: superiority on the conservative interval, equivalence by TOST",
                     "source": source})
    return rows


def frontier_model_claim(model: pd.DataFrame, front: pd.DataFrame, treatment: str, positive_detected: bool | None,
                    source: str, check: dict | None = None) -> dict:
    """Claim 7 on the fitted dose-response (conservative interval) beside the interpolation, and
    conditional on the positive control: a null where the instrument detects nothing is no answer.

    ``check`` (post hoc, ``edition.dose_fit_check`` and ``edition.speed_adjusted``): ``{"control": the
    constant of the treatment's l_risk, "fit": its row of the fit check, "adjusted": the speed-adjusted
    comparison with it}``. Where that constant itself misfits the curve, the fitted-model residual
    measures the curve's bend, so the verdict reads the speed-adjusted comparison instead, and says so."""
    row = {"claim": "Implied: the risk term works through the uncertainty information, not by slowing down "
                    "(less collision damage than a speed penalty driving as fast; the paper ran no such control)",
           "why": "damage per km at the treatment's mean speed against the speed penalty's dose-response: the fitted model "
                  "log y = a + b log v (conservative interval) and the interpolation through the dose means (percentile)",
           "source": source}
    m = model[(model["treatment"] == treatment) & (model["x"] == "mean_speed") & (model["y"] == "damage_per_km")]
    if not len(m) or not np.isfinite(m.iloc[0].get("relative_residual", np.nan)):
        return {**row, "ours": "too few seeds for the fitted model", "verdict": "not reproduced (no matched comparison)"}
    r = m.iloc[0]
    ours = (f"fitted: {r['relative_residual']:+.1%} [{r['conservative_low']:+.1%}, {r['conservative_high']:+.1%}], "
            f"{int(r['seeds'])} seeds")
    f = front[(front["treatment"] == treatment) & (front["x"] == "mean_speed") & (front["y"] == "damage_per_km")
              & (front["window"] == "all") & np.isfinite(pd.to_numeric(front["relative_residual"], errors="coerce"))]
    for _, fr in f.iterrows():
        ours += f"; {fr['curve']} interpolation {_fmt_ci(fr['relative_residual'], fr['relative_ci_low'], fr['relative_ci_high'], pct=True)}"
    verdict = _direction_verdict(r["relative_residual"], r["conservative_low"], r["conservative_high"])
    fit, adj = (check or {}).get("fit"), (check or {}).get("adjusted")
    misfit = fit is not None and bool(fit["misfit"]) and adj is not None and np.isfinite(adj.get("change", np.nan))
    if misfit:
        ours += (f"; post hoc: the constant of the same l_risk ({check['control']}) sits "
                 f"{_fmt_ci(fit['relative_residual'], fit['t_low'], fit['t_high'], pct=True)} from the fitted curve; "
                 f"speed-adjusted against it {_fmt_ci(adj['change'], adj['t_low'], adj['t_high'], pct=True)}, {adj['pairs']} paired seeds")
        verdict = _direction_verdict(adj["change"], adj["t_low"], adj["t_high"])
    if verdict.startswith("not reproduced") and positive_detected is False:
        verdict = "untested (the positive control is not detected either: the instrument cannot tell)"
    if misfit:
        verdict += (" (post hoc: the fitted curve misfits its own dose runs, so this reads the speed-adjusted comparison "
                    "with the constant of the same l_risk, not the fitted-model residual)")
    return {**row, "ours": ours, "verdict": verdict}


def relative_bins_claim(collisions: pd.DataFrame, treatment: str, control: str, constant: str | None, source: str) -> dict:
    """Claim 8 on bins relative to the control's own collision speeds (its pooled quartiles), not the
    paper's absolute 0-2 / 3-5 m/s (another simulator's speeds): more collisions in the control's lowest
    quartile and fewer in its upper half, per seed, paired; the constant beside it."""
    from uarl.analysis import stats

    base = collisions.loc[collisions["condition"] == control, "speed"].to_numpy(float)
    if len(base) < 8:
        return {"claim": "Fig. 4: fewer collisions at 3-5 m/s and more at 0-2 m/s than the baseline", "ours": "too few collisions",
                "verdict": "not reproduced (no data)", "why": "", "source": source}
    q25, q50 = np.quantile(base, [0.25, 0.5])

    def shares(cond):
        c = collisions[collisions["condition"] == cond]
        g = c.groupby("seed")["speed"]
        return g.apply(lambda s: (s < q25).mean()), g.apply(lambda s: (s >= q50).mean())

    def diff(a, b):
        seeds = sorted(set(a.index) & set(b.index))
        d = (a.loc[seeds] - b.loc[seeds]).to_numpy(float)
        return (d.mean(), *stats.t_interval(d)) if len(d) >= 3 else (np.nan, np.nan, np.nan)

    (c_lo, c_hi) = shares(control)
    out = {}
    for cond in [treatment] + ([constant] if constant else []):
        lo_s, hi_s = shares(cond)
        out[cond] = (diff(lo_s, c_lo), diff(hi_s, c_hi))
    (dl, dl_lo, dl_hi), (dh, dh_lo, dh_hi) = out[treatment]
    if not np.isfinite(dl_lo):
        verdict = "not reproduced (too few seeds)"
    elif dl_lo > 0 and dh_hi < 0:
        verdict = "reproduced (direction, on relative bins)"
    elif dl_hi < 0 or dh_lo > 0:
        verdict = "contradicted"
    else:
        verdict = "not reproduced (intervals include no change)"
    ours = (f"bins at the {control}'s collision-speed quartiles ({q25:.2f}, {q50:.2f} m/s): share below the lower quartile "
            f"{_fmt_ci(dl, dl_lo, dl_hi)}, share above the median {_fmt_ci(dh, dh_lo, dh_hi)} (differences against {control})")
    if constant:
        (kl, kl_lo, kl_hi), (kh, kh_lo, kh_hi) = out[constant]
        ours += f"; {constant}: {_fmt_ci(kl, kl_lo, kl_hi)}, {_fmt_ci(kh, kh_lo, kh_hi)}"
        if verdict.startswith("reproduced") and np.isfinite(kl_lo) and kl_lo > 0 and kh_hi < 0:
            verdict = "reproduced (direction, on relative bins; the information-free constant shifts them as well)"
    return {"claim": "Fig. 4: fewer collisions at 3-5 m/s and more at 0-2 m/s than the baseline", "ours": ours,
            "verdict": verdict, "why": "the paper's absolute bins are another simulator's speeds; relative bins test the same shift; "
                                       "per-seed shares, paired differences, t intervals", "source": source}


def _episode_rise(s: pd.DataFrame, ends: pd.DataFrame, column: str, horizon: int) -> dict:
    per_seed: dict = {}
    idx = s.set_index(["seed", "episode", "t"])[column].sort_index()
    for sd, ep, tend in ends.itertuples(index=False):
        if tend < horizon:
            continue
        e = idx.loc[(sd, ep)]
        late, early = e.loc[tend - 4:tend].mean(), e.loc[tend - horizon:tend - horizon + 4].mean()
        if np.isfinite(late) and np.isfinite(early):
            per_seed.setdefault(sd, []).append(late - early)
    return per_seed


def variance_rise_at_gap_claim(steps: pd.DataFrame, condition: str, source: str, horizon: int = 25, gap_bins: int = 10,
                         n_boot: int = 10_000, seed: int = 0) -> dict:
    """Claim 9 three ways: the raw rise of the signal before collisions (as the first study), the
    rise of what is left of it at a fixed gap ahead (the signal minus its mean in the gap's decile: how
    much of the rise is the obstacle coming closer), and the rise before off-road endings."""
    from uarl.analysis.effects import bootstrap_ci

    s = steps[steps["condition"] == condition].copy()
    gap = s["gap"].to_numpy(float)
    ok = np.isfinite(gap)
    s["gap_bin"] = -1
    if ok.sum() > gap_bins:
        s.loc[ok, "gap_bin"] = pd.qcut(gap[ok], gap_bins, labels=False, duplicates="drop")
    s["signal_at_gap"] = s["signal"] - s.groupby("gap_bin")["signal"].transform("mean")
    claim = "Fig. 5: the variance rises as the agent heads for the obstacle"
    parts, verdicts, n_coll = [], {}, 0
    for label, column, ending in (("raw", "signal", "collision"), ("at a fixed gap", "signal_at_gap", "collision"),
                                  ("before off-road endings", "signal", "off_road")):
        ends = s[s["termination"] == ending][["seed", "episode", "t"]]
        per = _episode_rise(s, ends, column, horizon)
        vals = np.array([np.mean(v) for v in per.values()])
        if ending == "collision" and column == "signal":
            n_coll = sum(len(v) for v in per.values())
        if len(vals) < 2:
            parts.append(f"{label}: no data")
            verdicts[label] = None
            continue
        lo, hi = bootstrap_ci(vals, np.mean, n_boot, seed)
        tlo, thi = (np.nan, np.nan)
        if len(vals) >= 3:
            from uarl.analysis import stats

            tlo, thi = stats.t_interval(vals)
        clo, chi = (min(lo, tlo), max(hi, thi)) if np.isfinite(tlo) else (lo, hi)
        parts.append(f"{label}: {_fmt_ci(vals.mean(), clo, chi)}")
        verdicts[label] = "rise" if clo > 0 else "fall" if chi < 0 else "none"
    raw, at_gap = verdicts.get("raw"), verdicts.get("at a fixed gap")
    if raw == "rise" and at_gap == "rise":
        verdict = "reproduced (and beyond the gap ahead)"
    elif raw == "rise":
        verdict = "reproduced only through the gap ahead (no rise at a fixed gap)"
    elif raw == "fall":
        verdict = "contradicted"
    else:
        verdict = "not reproduced (the interval includes no rise)" if raw else "not reproduced (no data)"
    return {"claim": claim,
            "ours": f"Var in the last 5 steps minus Var {horizon}-{horizon - 4} steps before the end ({n_coll} collision episodes of "
                    f"{condition}): " + "; ".join(parts),
            "verdict": verdict,
            "why": "per-seed mean of the per-episode rise; intervals the union of the bootstrap and t over seeds; 'at a fixed gap' "
                   "subtracts the signal's mean in the decile of the gap to the car ahead",
            "source": source}


def low_variance_share_claim(steps: pd.DataFrame, condition: str, source: str) -> dict:
    """Claim 10 with a criterion that can fail: an uninformative score puts half of the collision
    states below its median, a perfect one none. 'Low variance in some high-risk states' is borne out
    when the share is below one half (the signal is informative: t interval over seeds) and above 0."""
    from uarl.analysis import stats

    s = steps[(steps["condition"] == condition) & np.isfinite(steps["signal"])]
    shares = []
    for _, d in s.groupby("seed"):
        crash = d[d["termination"] == "collision"]
        if len(crash):
            shares.append(float((crash["signal"] < d["signal"].median()).mean()))
    shares = np.array(shares)
    claim = "Fig. 6: in some high-risk states the variance is low, underestimating the risk"
    if len(shares) < 3:
        return {"claim": claim, "ours": f"{len(shares)} seeds with collisions", "verdict": "not reproduced (too few seeds)",
                "why": "", "source": source}
    lo, hi = stats.t_interval(shares)
    if hi < 0.5 and shares.mean() > 0:
        verdict = "reproduced (informative, yet it misses some collision states)"
    elif lo > 0.5:
        verdict = "contradicted (collision states have lower variance than most)"
    else:
        verdict = "not reproduced (no better than an uninformative score, which leaves half below its median)"
    return {"claim": claim, "ours": f"share of collision states below the run's median Var {_fmt_ci(shares.mean(), lo, hi)} "
                                    f"({len(shares)} seeds; 0.5 = uninformative)",
            "verdict": verdict, "why": "per-seed share, t interval over seeds, against the 0.5 of a score with no information",
            "source": source}


def changes(ours: pd.DataFrame, first: pd.DataFrame) -> pd.DataFrame:
    """One row per claim whose verdict differs from the first study's ledger (matched by the claim's
    text up to the first parenthesis or colon)."""
    def key(c):
        return str(c).split(" (")[0].split(" against ")[0] + (" vs constant" if "no information" in str(c) else "")
    f = {key(r["claim"]): r for _, r in first.iterrows()}
    rows = []
    for _, r in ours.iterrows():
        old = f.get(key(r["claim"]))
        if old is not None and str(old["verdict"]) != str(r["verdict"]):
            rows.append({"claim": r["claim"], "first_study": old["verdict"], "second_edition": r["verdict"], "why": r["why"]})
    return pd.DataFrame(rows, columns=["claim", "first_study", "second_edition", "why"])
