"""Effects between conditions over seeds: interval estimates, paired tests, the headline table.

Every metric is computed per run (``uarl.analysis.metrics``), then summarised over seeds: the mean,
the IQM (interquartile mean) with a percentile bootstrap 95% CI over seeds (one condition is one
stratum: the stratified bootstrap of rliable, whose ``arch`` dependency does not import beside the
pinned pandas 3), and for comparisons the *paired* difference (seed k of every condition shares
warm-up actions, traffic and starts), its bootstrap CI over seeds, an exact paired permutation test
(all 2^n sign flips; ``scipy.stats.permutation_test``) and the probability of improvement
P(X_treatment < X_control) (Mann-Whitney, ties 1/2) with its bootstrap CI (``comparisons``).

The pre-registered comparison (``primary``): the paired relative change with its t, BCa and
percentile intervals and the conservative one (``stats.paired_effect``), superiority (the
conservative interval excludes 0) and TOST at the margin, the resolution (the change detected with
the declared power at these seeds and this spread), the paired correlation achieved and the seeds
the pairing saves; ``secondary``: a family of pairs, each pair's paired t-test adjusted by Holm.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats as sps

from uarl.analysis import paper, stats
from uarl.analysis.conditions import matched_constant
from uarl.analysis.metrics import METRICS



# --------------------------------------------------------------------------------------
# Interval estimates and tests over seeds
# --------------------------------------------------------------------------------------
def iqm(x) -> float:
    """Interquartile mean: the mean of the middle 50% (scipy's trim_mean at 25%)."""
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(sps.trim_mean(x, 0.25)) if len(x) else np.nan


def bootstrap_ci(x, statistic=iqm, n_boot: int = 10_000, seed: int = 0, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap CI of ``statistic`` over the values (seeds) of one condition."""
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    if len(x) < 2:
        return (np.nan, np.nan)
    rng = np.random.default_rng(seed)
    # one draw of every resample (the same numbers as n_boot draws of len(x) in turn) and, for the IQM and
    # the mean, one vectorised statistic: the same floats as the row-by-row loop (tests/test_analysis.py),
    # 60x faster (the loop over 640,000 resamples was 07's slowest cell at paper)
    draws = x[rng.integers(len(x), size=(n_boot, len(x)))]
    if statistic is iqm:
        reps = sps.trim_mean(draws, 0.25, axis=1)
    elif statistic is np.mean:
        reps = draws.mean(axis=1)
    else:
        reps = np.array([statistic(row) for row in draws])
    a = (1 - level) / 2
    lo, hi = np.quantile(reps[np.isfinite(reps)], [a, 1 - a])
    return float(lo), float(hi)


def probability_of_improvement(treat, control, lower_is_better: bool = True) -> float:
    """P(treatment better than control) for a random pair of seeds (Mann-Whitney; ties count 1/2)."""
    t, c = np.asarray(treat, float), np.asarray(control, float)
    t, c = t[np.isfinite(t)], c[np.isfinite(c)]
    if not len(t) or not len(c):
        return np.nan
    diff = t[:, None] - c[None, :]
    better = (diff < 0) if lower_is_better else (diff > 0)
    return float(better.mean() + 0.5 * (diff == 0).mean())


def _poi_rows(t: np.ndarray, c: np.ndarray, lower_is_better: bool) -> np.ndarray:
    """``probability_of_improvement`` of every row pair of two (resamples x seeds) arrays of finite values:
    the same floats (counts of pairs over n^2), without a Python call per resample."""
    diff = t[:, :, None] - c[:, None, :]
    better = (diff < 0) if lower_is_better else (diff > 0)
    return better.mean(axis=(1, 2)) + 0.5 * (diff == 0).mean(axis=(1, 2))


def detectable_change(sd_difference: float, mean_control: float, n: int, level: float = 0.95,
                      power: float = 0.8) -> float:
    """The smallest relative change of the mean that a paired comparison on ``n`` seeds detects
    with probability ``power`` at two-sided ``level`` (the paired t-test's minimum detectable
    effect, ``(t_{1-a/2} + t_power) sd(d) / sqrt(n)`` on ``n - 1`` degrees of freedom, divided by
    the control's mean): what the protocol can resolve if the per-seed spread stays as measured.
    NaN for n < 2 or an undefined spread."""
    if n < 2 or not np.isfinite(sd_difference) or not np.isfinite(mean_control) or mean_control == 0:
        return np.nan
    t = sps.t.ppf(1 - (1 - level) / 2, n - 1) + sps.t.ppf(power, n - 1)
    return float(t * sd_difference / np.sqrt(n) / abs(mean_control))


def seeds_needed(sd_difference: float, mean_control: float, effect: float, level: float = 0.95, power: float = 0.8,
                 max_seeds: int = 10_000) -> int | None:
    """The fewest paired seeds whose ``detectable_change`` is at most ``|effect|``; None if the
    spread is undefined or more than ``max_seeds`` would be needed."""
    for n in range(2, max_seeds + 1):
        mde = detectable_change(sd_difference, mean_control, n, level, power)
        if not np.isfinite(mde):
            return None
        if mde <= abs(effect):
            return n
    return None


def paired_comparison(treat: pd.Series, control: pd.Series, lower_is_better: bool | None, n_boot: int = 10_000,
                      seed: int = 0, level: float = 0.95) -> dict:
    """Treatment vs control on the seeds both have a finite value for (paired by seed).

    Returns n pairs, the mean difference and the relative change of the means with paired
    bootstrap CIs, the exact two-sided paired permutation p-value of the mean difference,
    and the probability of improvement with a bootstrap CI (NaN where undefined)."""
    both = pd.concat({"t": treat, "c": control}, axis=1).dropna()
    n = len(both)
    out = {"pairs": n, "mean_treatment": both["t"].mean() if n else np.nan, "mean_control": both["c"].mean() if n else np.nan}
    out["sd_difference"] = float(np.std(both["t"] - both["c"], ddof=1)) if n >= 2 else np.nan
    if n < 2:
        return {**out, "difference": np.nan, "difference_ci_low": np.nan, "difference_ci_high": np.nan,
                "relative_change": np.nan, "relative_ci_low": np.nan, "relative_ci_high": np.nan,
                "p_permutation": np.nan, "prob_improvement": np.nan, "poi_ci_low": np.nan, "poi_ci_high": np.nan}
    t, c = both["t"].to_numpy(float), both["c"].to_numpy(float)
    d = t - c
    rng = np.random.default_rng(seed)
    idx = rng.integers(n, size=(n_boot, n))
    diff_reps = d[idx].mean(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel_reps = t[idx].mean(1) / c[idx].mean(1) - 1
    lib = lower_is_better if lower_is_better is not None else True
    poi_reps = _poi_rows(t[idx[: min(n_boot, 2000)]], c[idx[: min(n_boot, 2000)]], lib)
    a = (1 - level) / 2

    def q(r):
        r = r[np.isfinite(r)]
        return tuple(float(v) for v in np.quantile(r, [a, 1 - a])) if len(r) else (np.nan, np.nan)

    if np.allclose(d, 0):
        p = 1.0
    else:
        res = sps.permutation_test((d,), np.mean, permutation_type="samples", n_resamples=np.inf if n <= 16 else 20_000,
                                   alternative="two-sided", random_state=seed)
        p = float(res.pvalue)
    rel = t.mean() / c.mean() - 1 if c.mean() != 0 else np.nan
    (dl, dh), (rl_, rh), (pl, ph) = q(diff_reps), q(rel_reps), q(poi_reps)
    return {**out, "difference": float(d.mean()), "difference_ci_low": dl, "difference_ci_high": dh,
            "relative_change": float(rel), "relative_ci_low": rl_, "relative_ci_high": rh, "p_permutation": p,
            "prob_improvement": probability_of_improvement(t, c, lib) if lower_is_better is not None else np.nan,
            "poi_ci_low": pl if lower_is_better is not None else np.nan, "poi_ci_high": ph if lower_is_better is not None else np.nan}


def summary(metrics: pd.DataFrame, window: str = "all", n_boot: int = 10_000, seed: int = 0) -> pd.DataFrame:
    """Per condition (in order of appearance): seeds, and for every metric its mean, IQM, the IQM's
    95% CI (``<metric>_ci_low/high``) and the mean's (``<metric>_mean_ci_low/high``)."""
    m = metrics[metrics["window"] == window]
    rows = {}
    for cond, g in m.groupby("condition", sort=False):
        row = {"seeds": int(g["seed"].nunique())}
        for name in METRICS:
            v = g[name].to_numpy(float)
            lo, hi = bootstrap_ci(v, iqm, n_boot, seed)
            mlo, mhi = bootstrap_ci(v, np.mean, n_boot, seed)
            row.update({name: float(np.nanmean(v)) if np.isfinite(v).any() else np.nan, f"{name}_iqm": iqm(v),
                        f"{name}_ci_low": lo, f"{name}_ci_high": hi, f"{name}_mean_ci_low": mlo, f"{name}_mean_ci_high": mhi})
        rows[cond] = row
    out = pd.DataFrame(rows).T
    out.index.name = "condition"
    return out


def comparisons(metrics: pd.DataFrame, pairs: list[tuple[str, str]], window: str = "all", n_boot: int = 10_000,
                seed: int = 0) -> pd.DataFrame:
    """Every metric of every (treatment, control) pair, paired by seed: one row each."""
    m = metrics[metrics["window"] == window]
    rows = []
    for treat, control in pairs:
        t = m[m["condition"] == treat].set_index("seed")
        c = m[m["condition"] == control].set_index("seed")
        for name, (lower, _) in METRICS.items():
            rows.append({"treatment": treat, "control": control, "window": window, "metric": name,
                         **paired_comparison(t[name], c[name], lower, n_boot, seed)})
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------
# The headline table
# --------------------------------------------------------------------------------------
HEADLINE_METRICS = ("mean_collision_speed", "collisions_per_km", "damage_per_km", "distance_per_episode", "off_road_rate",
                    "mean_speed", "collisions", "km")


COMPARED = ("mean_collision_speed", "damage_per_km")


def headline(summary: pd.DataFrame, comp: pd.DataFrame, conditions, ref: str) -> pd.DataFrame:
    """One row per condition: seeds, every metric (mean over seeds with its bootstrap 95% CI; IQM
    with its 95% CI) and, for
    ``COMPARED``, the paired relative change against ``ref`` and against the matched constant."""
    cols = ["seeds", "estimator", "l_risk"]
    out = pd.DataFrame(index=summary.index)
    by = {c.name: c for c in conditions}
    out["seeds"] = summary["seeds"].astype(int)
    out["estimator"] = [by[c].risk.estimator if by[c].risk else "-" for c in summary.index]
    out["l_risk"] = [by[c].l_risk for c in summary.index]
    for m in HEADLINE_METRICS:
        out[m] = summary[m]
        out[f"{m}_ci_low"] = summary[f"{m}_mean_ci_low"]
        out[f"{m}_ci_high"] = summary[f"{m}_mean_ci_high"]
        out[f"{m}_iqm"] = summary[f"{m}_iqm"]
        out[f"{m}_iqm_ci_low"] = summary[f"{m}_ci_low"]
        out[f"{m}_iqm_ci_high"] = summary[f"{m}_ci_high"]
        cols += [m, f"{m}_ci_low", f"{m}_ci_high", f"{m}_iqm", f"{m}_iqm_ci_low", f"{m}_iqm_ci_high"]
    c_all = comp[comp["window"] == "all"]
    for cond in summary.index:
        controls = {"baseline": ref, "constant": matched_constant(conditions, cond)}
        for label, control in controls.items():
            if control is None or control == cond:
                continue
            for m in COMPARED:
                r = c_all[(c_all["treatment"] == cond) & (c_all["control"] == control) & (c_all["metric"] == m)]
                if not len(r):
                    continue
                r = r.iloc[0]
                out.loc[cond, f"{m}_vs_{label}"] = r["relative_change"]
                out.loc[cond, f"{m}_vs_{label}_ci_low"] = r["relative_ci_low"]
                out.loc[cond, f"{m}_vs_{label}_ci_high"] = r["relative_ci_high"]
                out.loc[cond, f"{m}_vs_{label}_p"] = r["p_permutation"]
                out.loc[cond, f"{m}_vs_{label}_poi"] = r["prob_improvement"]
    rest = [c for c in out.columns if c not in cols]
    return out[cols + rest]


PAPER_EFFECT = paper.HEADLINE["change"]  # the paper's headline: mean collision speed 2.092 -> 1.932 m/s


def primary_lines(comp: pd.DataFrame, treatment: str | None, controls, required_seeds: int = 0) -> list[str]:
    """The primary comparison in words: mean collision speed, all of training; with
    ``required_seeds``, also the change the protocol resolves at that many seeds (projected from the
    measured spread while fewer are in) and the seeds the paper's effect would need."""
    if not treatment:
        return []
    lines = []
    c = comp[(comp["window"] == "all") & (comp["metric"] == "mean_collision_speed") & (comp["treatment"] == treatment)]
    for control in controls:
        r = c[c["control"] == control]
        if not len(r):
            lines.append(f"{treatment} vs {control}: not compared (no such pair)")
            continue
        r = r.iloc[0]
        if not np.isfinite(r["relative_ci_low"]):
            lines.append(f"{treatment} vs {control}: {int(r['pairs'])} paired seeds, too few for an interval")
            continue
        excludes = r["relative_ci_low"] > 0 or r["relative_ci_high"] < 0
        lines.append(
            f"mean collision speed, {treatment} vs {control}: {r['mean_control']:.3f} -> {r['mean_treatment']:.3f} m/s, "
            f"{r['relative_change']:+.1%} [95% CI {r['relative_ci_low']:+.1%}, {r['relative_ci_high']:+.1%}], "
            f"paired permutation p = {r['p_permutation']:.3g}, P(improvement) = {r['prob_improvement']:.2f}, "
            f"{int(r['pairs'])} paired seeds: the interval {'EXCLUDES' if excludes else 'does NOT exclude'} no change")
        if required_seeds:
            k = int(r["pairs"])
            n = max(k, required_seeds)
            mde = detectable_change(r["sd_difference"], r["mean_control"], n)
            n_paper = seeds_needed(r["sd_difference"], r["mean_control"], PAPER_EFFECT)
            where = (f"at these {n} paired seeds" if k >= required_seeds else
                     f"at {n} seeds, if the per-seed spread of {treatment} - {control} stays as measured on {k}")
            lines.append(f"resolution of {treatment} vs {control} {where}: changes beyond about ±{mde:.1%} detected with 80% power (paired t-test); "
                         f"the paper's effect, {PAPER_EFFECT:+.2%}, would need "
                         + (f"about {n_paper} seeds" if n_paper else "more than 10,000 seeds"))
    return lines


# --------------------------------------------------------------------------------------
# The pre-registered comparisons: superiority, TOST, resolution, Holm
# --------------------------------------------------------------------------------------
def _seed_values(per_seed: pd.DataFrame, condition: str, metric: str, window: str) -> pd.Series:
    d = per_seed[(per_seed["condition"] == condition) & (per_seed["window"] == window)]
    if metric not in d:
        return pd.Series(dtype=float)
    return d.set_index("seed")[metric].astype(float)


def paired_values(per_seed, treatment: str, control: str, metric: str, window: str = "all") -> tuple[np.ndarray, np.ndarray, list[int]]:
    """The two conditions' values on the seeds both have, with a finite, positive value."""
    t, c = _seed_values(per_seed, treatment, metric, window), _seed_values(per_seed, control, metric, window)
    seeds = sorted(s for s in set(t.index) & set(c.index) if np.isfinite(t[s]) and np.isfinite(c[s]) and t[s] > 0 and c[s] > 0)
    return t.loc[seeds].to_numpy(), c.loc[seeds].to_numpy(), seeds


def detectable(n: int, sd: float, power: float = 0.8, alpha: float = 0.05) -> float:
    """The smallest relative decrease a paired t-test detects with ``power`` at ``n`` pairs and a
    spread ``sd`` of the log ratios (as a positive fraction: 0.17 = changes beyond -17%)."""
    if n < 3 or not sd > 0:
        return math.nan
    lo, hi = 0.0, 10.0
    for _ in range(60):  # bisection on the log scale
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if stats.power_paired_t(n, mid, sd, alpha) < power else (lo, mid)
    return float(-math.expm1(-hi))


def primary(per_seed: pd.DataFrame, treatment: str, control: str, prereg, metric: str = "mean_collision_speed",
            window: str = "all", n_boot: int = 10_000, seed: int = 0) -> dict:
    """The pre-registered comparison (see the module's docstring); ``prereg`` is the study's
    ``PreregConfig`` (margin, effect, alpha, power)."""
    t, c, seeds = paired_values(per_seed, treatment, control, metric, window)
    out = {"treatment": treatment, "control": control, "metric": metric, "window": window, "pairs": len(seeds)}
    if len(seeds) < 3:
        return {**out, "error": f"{len(seeds)} paired seeds with a finite, positive {metric}: at least 3 needed"}
    eff = stats.paired_effect(t, c, 1 - prereg.alpha, n_boot, seed)
    eq = stats.tost(np.log(t / c), prereg.equivalence_margin, prereg.alpha)
    sd = eff["sd_log_ratio"]
    lt, lc = np.log(t), np.log(c)
    r = float(np.corrcoef(lt, lc)[0, 1]) if len(seeds) > 2 and lt.std() > 0 and lc.std() > 0 else math.nan
    sd_unpaired = float(math.sqrt(lt.var(ddof=1) + lc.var(ddof=1)))
    effect = math.log1p(prereg.superiority_effect)
    n_paired = stats.seeds_for(stats.power_paired_t, target=prereg.power, effect=effect, sd=sd, alpha=prereg.alpha)
    n_unpaired = stats.seeds_for(stats.power_paired_t, target=prereg.power, effect=effect, sd=sd_unpaired, alpha=prereg.alpha)
    cons = eff["conservative"]
    return {**out, "seeds": seeds, "mean_control": float(c.mean()), "mean_treatment": float(t.mean()), **eff,
            "superiority": "lower" if cons[1] < 0 else "higher" if cons[0] > 0 else "none",
            "tost": eq, "resolution": detectable(len(seeds), sd, prereg.power, prereg.alpha),
            "paired_correlation": r, "sd_unpaired": sd_unpaired,
            "seeds_needed_paired": n_paired, "seeds_needed_unpaired": n_unpaired,
            "excludes_paper_effect": bool(not cons[0] <= prereg.superiority_effect <= cons[1])}


def primary_text(p: dict, prereg) -> list[str]:
    """The primary comparison in words (superiority, TOST, resolution, pairing)."""
    if "error" in p:
        return [f"{p['treatment']} vs {p['control']} ({p['metric']}): {p['error']}"]
    f = lambda iv: f"[{iv[0]:+.1%}, {iv[1]:+.1%}]"  # noqa: E731
    sup = {"lower": f"SUPERIOR: {p['treatment']} lowers it (the conservative interval lies below 0)",
           "higher": f"{p['treatment']} RAISES it (the conservative interval lies above 0)",
           "none": "no difference shown (the conservative interval includes 0)"}[p["superiority"]]
    eq = p["tost"]
    lines = [
        f"{p['metric'].replace('_', ' ')}, {p['treatment']} vs {p['control']}, {p['pairs']} paired seeds: "
        f"{p['mean_control']:.3f} -> {p['mean_treatment']:.3f}, change {p['change']:+.2%}; 95% intervals: t {f(p['t'])}, "
        f"BCa {f(p['bca'])}, percentile {f(p['percentile'])}; conservative (t union BCa) {f(p['conservative'])}; "
        f"paired t-test p = {p['p_t']:.3g}: {sup}",
        f"equivalence (TOST at ±{prereg.equivalence_margin:.2%}): 90% t interval {f(eq['interval_90'])}, p = {eq['p']:.3g}: "
        + ("EQUIVALENT within the margin" if eq["equivalent"] else "equivalence NOT shown"),
        f"the paper's effect ({prereg.superiority_effect:+.2%}) is "
        + ("outside" if p["excludes_paper_effect"] else "inside") + " the conservative interval",
        f"resolution: at {p['pairs']} seeds and this spread (sd of the log ratio {p['sd_log_ratio']:.3f}) a decrease beyond "
        f"{p['resolution']:.1%} is detected with {prereg.power:.0%} power; the paper's effect needs "
        f"{p['seeds_needed_paired'] if p['seeds_needed_paired'] else '> 1000'} paired seeds",
        f"pairing: correlation of the paired runs' log values {p['paired_correlation']:+.2f} (the first study: +0.06); "
        f"unpaired, the paper's effect would need {p['seeds_needed_unpaired'] if p['seeds_needed_unpaired'] else '> 1000'} seeds",
    ]
    return lines


def secondary(per_seed: pd.DataFrame, pairs, metric: str = "mean_collision_speed", window: str = "all",
              alpha: float = 0.05, n_boot: int = 10_000, seed: int = 0) -> pd.DataFrame:
    """Each (treatment, control) of the family: the paired effect and its paired t-test, Holm-adjusted."""
    rows, pvals = [], {}
    for t_name, c_name in pairs:
        t, c, seeds = paired_values(per_seed, t_name, c_name, metric, window)
        key = f"{t_name} vs {c_name}"
        if len(seeds) < 3:
            rows.append({"pair": key, "treatment": t_name, "control": c_name, "pairs": len(seeds)})
            continue
        e = stats.paired_effect(t, c, 1 - alpha, n_boot, seed)
        pvals[key] = e["p_t"]
        rows.append({"pair": key, "treatment": t_name, "control": c_name, "pairs": len(seeds), "change": e["change"],
                     "t_low": e["t"][0], "t_high": e["t"][1], "bca_low": e["bca"][0], "bca_high": e["bca"][1],
                     "conservative_low": e["conservative"][0], "conservative_high": e["conservative"][1], "p_t": e["p_t"]})
    out = pd.DataFrame(rows)
    if out.empty:
        return out
    adj = stats.holm(pvals, alpha) if pvals else {}
    out["p_holm"] = [adj.get(k, {}).get("p_holm", np.nan) for k in out["pair"]]
    out["reject_holm"] = [bool(adj.get(k, {}).get("reject", False)) for k in out["pair"]]
    out.insert(4, "metric", metric)
    return out
