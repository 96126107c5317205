"""The second edition's analyses: the answer at the paper's resolution, a positive control,
a fitted dose-response model, deployment, and the mechanism behind a null.

Everything here reads per-seed tables (``study.per_seed_metrics``), the runs' steps
(``logs.load_steps``) and their evaluation episodes (``evaluation.csv``); nothing runs a simulator.

* ``primary``: the pre-registered comparison of a treatment with a control on one metric: the
  paired relative change with its t, BCa and percentile intervals and the conservative one
  (``stats.paired_effect``), superiority (the conservative interval excludes 0) and TOST at the
  margin, the resolution (the change detected with the declared power at these seeds and this
  spread), the paired correlation achieved and the seeds the pairing saves.
* ``secondary``: the secondary family, each pair's paired t-test adjusted by Holm.
* ``dose_model``: the speed penalty's dose-response as a fitted model, ``log y = a + b log x``
  over every seed of the dose conditions (the control and the constants); a treatment's relative
  residual ``exp(mean_i [log y_i - a - b log x_i]) - 1`` over its seeds, with a t interval
  (residual spread and the fit's prediction error at the treatment's mean log x) and a BCa and a
  percentile bootstrap (seeds resampled within every condition, the model refitted each time);
  ``below`` when the conservative interval (t union BCa) lies below 0. The piecewise
  interpolation (``study.frontier``) is the model-free view beside it. ``dose_fit_check`` and
  ``speed_adjusted`` (added after the results, reported as post hoc) check the fit: each dose
  condition's own residual, and the treatment against the constant of its ``l_risk`` moved along the
  fitted slope only.
* ``positive_control``: the verdict for every condition with role ``positive_control``.
* ``deployment``: the final policies on the fixed evaluation episodes, per seed and map, and the
  competence gate per run.
* ``mechanism``: how much the penalty's g carries beyond speed on the agent's own states: the share
  of g's variance within speed strata, and g's AUROC for a collision within k steps, within speed
  strata (an AUROC of 0.5 there: g says nothing that speed does not).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats as sps

from uarl import artifacts, config, stages
from uarl.analysis import claims, stats
from uarl.rl import logs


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


# --------------------------------------------------------------------------------------
# The dose-response as a fitted model
# --------------------------------------------------------------------------------------
def _fit(lx: np.ndarray, ly: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """OLS of ly on [1, lx]: coefficients, their covariance, residual variance."""
    X = np.column_stack([np.ones_like(lx), lx])
    beta, *_ = np.linalg.lstsq(X, ly, rcond=None)
    resid = ly - X @ beta
    dof = max(len(ly) - 2, 1)
    s2 = float(resid @ resid / dof)
    cov = s2 * np.linalg.inv(X.T @ X)
    return beta, cov, s2


def _points(per_seed, condition: str, x: str, y: str, window: str) -> pd.DataFrame:
    d = per_seed[(per_seed["condition"] == condition) & (per_seed["window"] == window)][["seed", x, y]].astype(float)
    return d[np.isfinite(d[x]) & np.isfinite(d[y]) & (d[x] > 0) & (d[y] > 0)]


def _dose_fit(per_seed, dose, x: str, y: str, window: str):
    """The dose runs with positive x and y, by condition, and the power law fitted to all of them:
    ``(points, log x, log y, beta, cov)``; ``None`` where fewer than 3 runs or 2 conditions remain."""
    pts = {c: _points(per_seed, c, x, y, window) for c in dose}
    pts = {c: d for c, d in pts.items() if len(d)}
    if sum(len(d) for d in pts.values()) < 3 or len(pts) < 2:
        return None
    lx = np.concatenate([np.log(d[x].to_numpy()) for d in pts.values()])
    ly = np.concatenate([np.log(d[y].to_numpy()) for d in pts.values()])
    beta, cov, _ = _fit(lx, ly)
    return pts, lx, ly, beta, cov


def dose_model(per_seed: pd.DataFrame, treatments, dose, x: str = "mean_speed", y: str = "damage_per_km",
               window: str = "all", level: float = 0.95, n_boot: int = 2000, seed: int = 0) -> pd.DataFrame:
    """Every treatment against the fitted dose-response ``log y = a + b log x`` (module docstring).

    Columns: the fit (a, b, the dose runs used, their x range), the treatment's seeds, its mean x and
    y, ``relative_residual`` with ``t_*``, ``bca_*``, ``percentile_*`` and ``conservative_*``
    intervals, ``inside`` (its mean x within the dose runs' x range: no extrapolation) and ``below``
    / ``above`` (the conservative interval excludes 0)."""
    fitted = _dose_fit(per_seed, dose, x, y, window)
    if fitted is None:
        return pd.DataFrame([{"treatment": t, "x": x, "y": y, "window": window, "error": "fewer than 3 dose runs"}
                             for t in treatments])
    pts, lx_d, _, beta, cov = fitted
    dose_pts = list(pts.values())
    rows = []
    a = (1 - level) / 2
    for treat in treatments:
        tp = _points(per_seed, treat, x, y, window)
        row = {"treatment": treat, "x": x, "y": y, "window": window, "a": float(beta[0]), "b": float(beta[1]),
               "cov_aa": float(cov[0, 0]), "cov_ab": float(cov[0, 1]), "cov_bb": float(cov[1, 1]),
               "dose_runs": len(lx_d), "dose_x_low": float(np.exp(lx_d.min())), "dose_x_high": float(np.exp(lx_d.max())),
               "seeds": len(tp)}
        if len(tp) < 3:
            rows.append({**row, "error": f"{len(tp)} seeds with positive {x} and {y}"})
            continue
        lx_t, ly_t = np.log(tp[x].to_numpy()), np.log(tp[y].to_numpy())
        # the dose conditions' logs once (the log of a resample is the resample of the logs, to the bit)
        dose_lx = [np.log(d[x].to_numpy()) for d in dose_pts]
        dose_ly = [np.log(d[y].to_numpy()) for d in dose_pts]

        def stat(*samples):  # samples: index arrays into the treatment and each dose condition
            ti, *di = samples
            lx = np.concatenate([v[i] for v, i in zip(dose_lx, di)])
            ly = np.concatenate([v[i] for v, i in zip(dose_ly, di)])
            b_, *_ = _fit(lx, ly)
            return float(np.mean(ly_t[ti] - b_[0] - b_[1] * lx_t[ti]))

        idx = [np.arange(len(tp))] + [np.arange(len(d)) for d in dose_pts]
        res = stat(*idx)
        n = len(tp)
        resid = ly_t - beta[0] - beta[1] * lx_t
        g = np.array([1.0, lx_t.mean()])
        se = math.sqrt(resid.var(ddof=1) / n + float(g @ cov @ g))
        half = sps.t.ppf(1 - a, n - 1) * se
        t_iv = (res - half, res + half)
        boots = {}
        for method in ("BCa", "percentile"):
            try:
                b = sps.bootstrap(idx, stat, n_resamples=n_boot, method=method, confidence_level=level, vectorized=False,
                                  rng=np.random.default_rng(seed))
                boots[method] = (float(b.confidence_interval.low), float(b.confidence_interval.high))
            except ValueError:  # a degenerate resample (e.g. too few distinct points)
                boots[method] = (math.nan, math.nan)
        bca = boots["BCa"]
        cons = (min(t_iv[0], bca[0]) if np.isfinite(bca[0]) else t_iv[0], max(t_iv[1], bca[1]) if np.isfinite(bca[1]) else t_iv[1])
        rel = math.expm1
        rows.append({**row, "x_treatment": float(np.exp(lx_t).mean()), "y_treatment": float(np.exp(ly_t).mean()),
                     "relative_residual": rel(res), "t_low": rel(t_iv[0]), "t_high": rel(t_iv[1]),
                     "bca_low": rel(bca[0]), "bca_high": rel(bca[1]),
                     "percentile_low": rel(boots["percentile"][0]), "percentile_high": rel(boots["percentile"][1]),
                     "conservative_low": rel(cons[0]), "conservative_high": rel(cons[1]),
                     "inside": bool(lx_d.min() <= lx_t.mean() <= lx_d.max()),
                     "below": bool(cons[1] < 0), "above": bool(cons[0] > 0)})
    return pd.DataFrame(rows)


def dose_fit_check(per_seed: pd.DataFrame, dose, x: str = "mean_speed", y: str = "damage_per_km", window: str = "all",
                   level: float = 0.95) -> pd.DataFrame:
    """Lack of fit of ``dose_model``'s power law (a check added after the second edition's results, not a
    pre-registered test): every dose condition's own relative residual ``exp(mean log residual) - 1``
    against the model fitted to all dose runs, with a t interval over its seeds; ``misfit`` when that
    interval excludes 0. A power law that fits puts every dose condition at 0; where the one beside a
    treatment is not, the treatment's residual measures the curve's bend there, not its signal."""
    fitted = _dose_fit(per_seed, dose, x, y, window)
    if fitted is None:
        return pd.DataFrame(columns=["condition", "x", "y", "window", "seeds", "x_mean", "relative_residual",
                                     "t_low", "t_high", "misfit"])
    pts, _, _, beta, _ = fitted
    rows = []
    for c, d in pts.items():
        r = np.log(d[y].to_numpy()) - beta[0] - beta[1] * np.log(d[x].to_numpy())
        lo, hi = stats.t_interval(r, level) if len(r) >= 2 else (math.nan, math.nan)
        rows.append({"condition": c, "x": x, "y": y, "window": window, "seeds": len(r), "x_mean": float(d[x].mean()),
                     "relative_residual": math.expm1(float(r.mean())), "t_low": math.expm1(lo), "t_high": math.expm1(hi),
                     "misfit": bool(np.isfinite(lo) and (lo > 0 or hi < 0))})
    return pd.DataFrame(rows)


def speed_adjusted(per_seed: pd.DataFrame, treatment: str, control: str, b: float, x: str = "mean_speed",
                   y: str = "damage_per_km", window: str = "all", level: float = 0.95) -> dict:
    """The treatment against one dose condition moved to the treatment's speed, paired by seed: per seed
    ``log(y_t / y_c) - b log(x_t / x_c)`` with the fitted slope ``b`` (only the curve's local slope is
    assumed, not its shape over all doses; a check added with ``dose_fit_check``): its relative change,
    t interval and the pairs used."""
    t, c = _points(per_seed, treatment, x, y, window).set_index("seed"), _points(per_seed, control, x, y, window).set_index("seed")
    seeds = sorted(set(t.index) & set(c.index))
    out = {"treatment": treatment, "control": control, "x": x, "y": y, "window": window, "b": float(b), "pairs": len(seeds)}
    if len(seeds) < 3:
        return {**out, "change": math.nan, "t_low": math.nan, "t_high": math.nan}
    t, c = t.loc[seeds], c.loc[seeds]
    d = np.log(t[y] / c[y]).to_numpy() - b * np.log(t[x] / c[x]).to_numpy()
    lo, hi = stats.t_interval(d, level)
    return {**out, "speed_ratio": math.expm1(float(np.log(t[x] / c[x]).mean())), "change": math.expm1(float(d.mean())),
            "t_low": math.expm1(lo), "t_high": math.expm1(hi)}


def fit_check_lines(fit: pd.DataFrame, adjusted: list[dict]) -> list[str]:
    """The model check's lines for ``answer.md`` (post hoc, labelled so)."""
    if not len(fit):
        return []
    cells = ", ".join(f"{r['condition']} {r['relative_residual']:+.1%} [{_pct(r['t_low'])}, {_pct(r['t_high'])}]"
                      for _, r in fit.iterrows())
    n_mis = int(fit["misfit"].sum())
    lines = [f"model check (post hoc, not pre-registered): the dose runs' own residuals against the fitted curve (t 95%): "
             f"{cells}: " + (f"the power law MISFITS its own dose runs ({n_mis} of {len(fit)} intervals exclude 0): a fitted-model "
                             "verdict reads against the residual of the dose condition beside it" if n_mis else
                             "every interval includes 0 (no misfit shown)")]
    for a in adjusted:
        if np.isfinite(a.get("change", np.nan)):
            lines.append(f"speed-adjusted against the constant of the same l_risk (post hoc; per seed log damage ratio minus "
                         f"b = {a['b']:.2f} times the log speed ratio): {a['treatment']} vs {a['control']} {a['change']:+.1%} "
                         f"[{_pct(a['t_low'])}, {_pct(a['t_high'])}] at {a['speed_ratio']:+.1%} speed, {a['pairs']} paired seeds")
    return lines


def model_curve(fit_row, xs, level: float = 0.95) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fitted dose-response's mean y at ``xs`` with its pointwise confidence band (a row of ``dose_model``)."""
    lx = np.log(np.asarray(xs, dtype=float))
    mid = fit_row["a"] + fit_row["b"] * lx
    se = np.sqrt(fit_row["cov_aa"] + 2 * lx * fit_row["cov_ab"] + lx ** 2 * fit_row["cov_bb"])
    z = sps.norm.ppf(0.5 + level / 2)
    return np.exp(mid), np.exp(mid - z * se), np.exp(mid + z * se)


def positive_control(per_seed: pd.DataFrame, conditions, model: pd.DataFrame, front: pd.DataFrame, matched: dict,
                     prereg, n_boot: int = 10_000, seed: int = 0) -> tuple[pd.DataFrame, list[str]]:
    """The verdict for every ``positive_control`` condition: below the fitted dose-response (damage
    per km at its mean speed) with a conservative interval that excludes 0 -> the instrument detects
    an informative signal. Beside it: the interpolated curve (``study.frontier``, percentile) and the
    paired effect against the constant of the same dose (``matched``: name -> constant)."""
    rows, lines = [], []
    for c in conditions:
        if c.kind != "positive_control":
            continue
        m = model[(model["treatment"] == c.name) & (model["x"] == "mean_speed") & (model["y"] == "damage_per_km")]
        f = front[(front["treatment"] == c.name) & (front["x"] == "mean_speed") & (front["y"] == "damage_per_km")
                  & (front["window"] == "all")]
        row = {"condition": c.name}
        if len(m) and "relative_residual" in m and np.isfinite(m.iloc[0].get("relative_residual", np.nan)):
            r = m.iloc[0]
            row.update({"seeds": int(r["seeds"]), "model_relative_residual": r["relative_residual"],
                        "model_conservative_low": r["conservative_low"], "model_conservative_high": r["conservative_high"],
                        "model_inside": bool(r["inside"]), "detected": bool(r["below"])})
        else:
            row.update({"detected": False})
        for _, fr in f.iterrows():
            row[f"interp_{fr['curve']}_relative_residual"] = fr["relative_residual"]
            row[f"interp_{fr['curve']}_ci_low"] = fr["relative_ci_low"]
            row[f"interp_{fr['curve']}_ci_high"] = fr["relative_ci_high"]
        ctrl = matched.get(c.name)
        if ctrl:
            for metric in ("damage_per_km", "mean_collision_speed"):
                t, k, seeds = paired_values(per_seed, c.name, ctrl, metric)
                if len(seeds) >= 3:
                    e = stats.paired_effect(t, k, 1 - prereg.alpha, n_boot, seed)
                    row.update({f"{metric}_vs_{ctrl}": e["change"], f"{metric}_vs_{ctrl}_low": e["conservative"][0],
                                f"{metric}_vs_{ctrl}_high": e["conservative"][1], f"{metric}_vs_{ctrl}_pairs": len(seeds)})
        rows.append(row)
        if "model_relative_residual" in row:
            lines.append(
                f"positive control {c.name} ({row['seeds']} seeds): damage per km at its mean speed against the fitted speed-penalty "
                f"curve {row['model_relative_residual']:+.1%}, conservative 95% interval [{row['model_conservative_low']:+.1%}, "
                f"{row['model_conservative_high']:+.1%}]"
                + ("" if row["model_inside"] else " (its mean speed lies outside the dose runs': extrapolated)")
                + (": the instrument DETECTS it (below the curve, the interval excludes 0)" if row["detected"] else
                   ": NOT detected (the interval includes 0 or lies above): the study's tests are not shown to detect an "
                   "informative signal at this dose"))
        else:
            lines.append(f"positive control {c.name}: too few seeds with collisions for the fitted curve; not detected")
        if ctrl and f"damage_per_km_vs_{ctrl}" in row:
            lines.append(f"{c.name} vs {ctrl} (same l_risk): damage per km {row[f'damage_per_km_vs_{ctrl}']:+.1%} "
                         f"[{row[f'damage_per_km_vs_{ctrl}_low']:+.1%}, {row[f'damage_per_km_vs_{ctrl}_high']:+.1%}], mean "
                         f"collision speed {row.get(f'mean_collision_speed_vs_{ctrl}', math.nan):+.1%} (conservative 95% intervals)")
    return pd.DataFrame(rows), lines


# --------------------------------------------------------------------------------------
# Doses, deployment, mechanism
# --------------------------------------------------------------------------------------
def on_policy_g(steps: pd.DataFrame, learning_starts: int) -> float:
    """The dose a placebo must match: the mean g over the scored states the agent itself visited after
    ``learning_starts`` (the pilot's measure, ``uarl.procedures.pilot``, and the study's check of it)."""
    s = steps[steps["step"] > learning_starts]
    if "scored" in s:
        s = s[s["scored"]]
    g = s["g"].astype(float)
    return float(g[np.isfinite(g)].mean()) if len(g) else math.nan


def on_policy_dose(steps: pd.DataFrame, learning_starts: int) -> pd.DataFrame:
    """Per (condition, seed): the on-policy mean g (``on_policy_g``) and the risk penalty per km over all
    of training (``c_risk`` summed over the km driven)."""
    from uarl.analysis.study import step_distance

    keep = ("condition", "seed", "episode", "distance", "step", "scored", "g", "c_risk", "speed")
    s = steps[[c for c in keep if c in steps.columns]].copy()  # the columns read here: the same values, a smaller copy
    s["dist_step"] = step_distance(s)
    rows = []
    for (cond, seed), d in s.groupby(["condition", "seed"], observed=True):
        rows.append({"condition": cond, "seed": int(seed), "mean_g": on_policy_g(d, learning_starts),
                     "risk_cost_per_km": float(d["c_risk"].sum() / (d["dist_step"].sum() / 1000.0)),
                     "mean_speed": float(d["speed"].mean())})
    return pd.DataFrame(rows)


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


# --------------------------------------------------------------------------------------
# The answer, in words
# --------------------------------------------------------------------------------------
def _pct(v) -> str:
    return f"{v:+.1%}" if v is not None and np.isfinite(v) else "n/a"


INTERIM = "- INTERIM:"
"""How ``answer.md`` opens its line while a condition has fewer seeds than pre-registered."""


def answer(*, study, primaries: list[dict], model: pd.DataFrame, pc_lines: list[str], second: pd.DataFrame,
           doses: pd.DataFrame, deploy: pd.DataFrame | None, per_run_deploy: pd.DataFrame | None,
           mech: pd.DataFrame | None, prereg_state: str, interp_lines: list[str], planned: dict,
           fit_lines: list[str] = ()) -> str:
    """``figures/answer.md`` of the second edition: every verdict the protocol names, with its numbers."""
    p, R = study.prereg, study.results
    lines = ["# The study's answer, second edition (written by notebooks/07_results.py)", "",
             f"- protocol: {prereg_state}"]
    seeds = {c.name: len(study.seeds_of(c)) for c in study.conditions}
    have = {c: int(doses.loc[doses["condition"] == c, "seed"].nunique()) for c in seeds} if len(doses) else {}
    short = [f"{c} {have.get(c, 0)} of {n}" for c, n in seeds.items() if have.get(c, 0) < n]
    if short:
        lines.append(f"{INTERIM} fewer seeds than pre-registered ({', '.join(short)}); no verdict below is final")
    need = ", ".join(f"{k} {v}" for k, v in planned.items() if v)
    if need:
        # the spread the protocol declares (prereg.pilot_sd_log_ratio): a replication (paper_sac) declares another
        # study's pilot, so the line names the number, not only "the pilot's"
        lines.append(f"- seeds the primary comparison needs at the pre-registered paired spread (sd of the log ratio "
                     f"{p.pilot_sd_log_ratio:.3g}, {p.power:.0%} power): {need}")
    lines += ["", "## Primary comparison (mean collision speed, all of training)", ""]
    for pr in primaries:
        lines += [f"- {t}" for t in primary_text(pr, p)]
    lines += ["", "## Positive control", ""] + [f"- {t}" for t in pc_lines or ["no condition with role positive_control"]]
    lines += ["", "## Against the speed penalty's dose-response (damage per km at the same mean speed)", ""]
    fm = model[(model["x"] == "mean_speed") & (model["y"] == "damage_per_km")] if len(model) else model
    for _, r in fm.iterrows():
        if not np.isfinite(r.get("relative_residual", np.nan)):
            lines.append(f"- {r['treatment']}: {r.get('error', 'no fit')}")
            continue
        verdict = "BELOW the curve" if r["below"] else "ABOVE the curve" if r["above"] else "not distinguishable from the curve"
        lines.append(f"- fitted model (log damage = a + b log speed, b = {r['b']:.2f}, {int(r['dose_runs'])} dose runs): "
                     f"{r['treatment']} {r['relative_residual']:+.1%}, t [{_pct(r['t_low'])}, {_pct(r['t_high'])}], "
                     f"BCa [{_pct(r['bca_low'])}, {_pct(r['bca_high'])}], percentile [{_pct(r['percentile_low'])}, "
                     f"{_pct(r['percentile_high'])}], {int(r['seeds'])} seeds: {verdict} (conservative interval)"
                     + ("" if r["inside"] else "; extrapolated (mean speed outside the dose runs')"))
    lines += [f"- interpolation: {t}" for t in interp_lines]
    lines += [f"- {t}" for t in fit_lines]
    lines += ["", "## Secondary family (paired t-tests, Holm)", ""]
    if second is not None and len(second) and "p_holm" in second:
        for _, r in second.iterrows():
            if not np.isfinite(r.get("change", np.nan)):
                lines.append(f"- {r['pair']}: {int(r['pairs'])} paired seeds, not tested")
                continue
            lines.append(f"- {r['pair']} ({r['metric'].replace('_', ' ')}): {r['change']:+.1%} [{r['conservative_low']:+.1%}, "
                         f"{r['conservative_high']:+.1%}], p = {r['p_t']:.3g}, Holm p = {r['p_holm']:.3g}: "
                         + ("rejects no difference" if r["reject_holm"] else "no difference shown"))
    else:
        lines.append("- none declared")
    lines += ["", "## Doses on the agents' own states", ""]
    if len(doses):
        d = doses.groupby("condition", observed=True, sort=False)[["mean_g", "risk_cost_per_km"]].mean()
        for c in study.conditions:
            if c.risk is not None and c.name in d.index:
                lines.append(f"- {c.name} (l_risk {c.l_risk:g}): on-policy mean g {d.loc[c.name, 'mean_g']:.4f}, risk penalty "
                             f"{d.loc[c.name, 'risk_cost_per_km']:.1f} per km")
    lines += ["", "## Deployment (final policies, deterministic, fixed evaluation episodes)", ""]
    if deploy is None:
        lines.append("- not evaluated (run.eval_episodes_per_map 0)")
    else:
        for c, d in deploy.groupby("condition", sort=False):
            cells = ", ".join(f"{r['map']} {r['limit_rate']:.2f}" for _, r in d.iterrows())
            dmg = ", ".join(f"{r['map']} {r['damage_per_km']:.1f}" for _, r in d.iterrows())
            lines.append(f"- {c}: limit rate {cells}; damage per km {dmg}")
        runs = per_run_deploy.drop_duplicates(["condition", "seed"])
        lines.append(f"- competence gate (limit rate >= {p.competence_gate:.0%} on every training map): "
                     f"{int(runs['passes_gate'].sum())} of {len(runs)} runs pass (none dropped)")
    lines += ["", "## Mechanism: what g carries beyond speed", ""]
    if mech is None or not len(mech):
        lines.append("- no risk condition")
    else:
        k = R.mechanism_k[0]
        for _, r in mech.iterrows():
            lines.append(f"- {r['condition']}: share of g's variance within speed deciles {r['g_var_within_speed']:.2f}; AUROC "
                         f"for a collision within {k} steps: g {r.get(f'auroc_g_k{k}', np.nan):.3f}, g within speed strata "
                         f"{r.get(f'auroc_g_k{k}_at_speed', np.nan):.3f}, speed alone {r.get(f'auroc_speed_k{k}', np.nan):.3f} "
                         f"({int(r['seeds'])} seeds)")
    return "\n".join(lines) + "\n"


def reanalyse(profile: str, out=None, n_boot: int = 2000) -> str:
    """The second edition's instrument on any study's records (the first study's included), without
    touching its figures: the primary comparisons, the fitted dose-response, the mechanism, the doses
    and the corrected claims, written to ``out`` (default ``build/<profile>/edition2``)."""
    from uarl.analysis import study as st
    from uarl.paths import BUILD
    S = stages.Stages(profile, {})
    study, runs = S.study, S.analysis_runs
    out = Path(out) if out else BUILD / profile / "edition2"
    _, collisions = logs.load_logs(runs)
    steps = logs.load_steps(runs)
    per_seed = st.per_seed_metrics(steps, study.algo.learning_starts)
    R, ref = study.results, study.results.compare_to
    prim = [primary(per_seed, R.primary_treatment, c, study.prereg, n_boot=n_boot, seed=study.seed)
            for c in R.primary_controls] if R.primary_treatment else []
    dose = st.dose_response(study.conditions)
    signals = [c.name for c in study.conditions if c.risk is not None and c.kind != "dose"]  # the dose curve is the reference
    model = dose_model(per_seed, signals, dose, n_boot=n_boot, seed=study.seed)
    mech = mechanism_summary(mechanism(steps, [c for c in study.conditions if c.risk is not None], R.mechanism_k))
    doses = on_policy_dose(steps, study.algo.learning_starts).groupby("condition", observed=True, sort=False)[["mean_g", "risk_cost_per_km"]].mean()
    constant = st.matched_constant(study.conditions, R.primary_treatment) if R.primary_treatment else None
    rows = []
    if R.primary_treatment:
        by = {p["control"]: p for p in prim}
        k_vs_b = primary(per_seed, constant, ref, study.prereg, n_boot=n_boot, seed=study.seed) if constant else None
        rows += claims.headline_claims2(by.get(constant), by.get(ref), k_vs_b, "study_per_seed")
        rows.append(claims.relative_bins_claim(collisions, R.primary_treatment, ref, constant, "collisions"))
        rows.append(claims.variance_rise_at_gap_claim(steps, R.primary_treatment, "steps", n_boot=n_boot, seed=study.seed))
        rows.append(claims.low_variance_share_claim(steps, R.primary_treatment, "steps"))
    out.mkdir(parents=True, exist_ok=True)
    artifacts.write_table(model.set_index("treatment"), out, "dose_model")
    artifacts.write_table(mech.set_index("condition"), out, "mechanism")
    claims.write(rows, out, "claims")
    lines = [f"# The second edition's instrument on profile `{profile}` ({len(runs)} runs; uarl.analysis.edition.reanalyse)", ""]
    for p in prim:
        lines += [f"- {t}" for t in primary_text(p, study.prereg)]
    for _, r in model.iterrows():
        if np.isfinite(r.get("relative_residual", np.nan)):
            lines.append(f"- {r['treatment']} against the fitted dose-response (b = {r['b']:.2f}): {r['relative_residual']:+.1%} "
                         f"[{r['conservative_low']:+.1%}, {r['conservative_high']:+.1%}]: "
                         + ("below" if r["below"] else "above" if r["above"] else "not distinguishable"))
    lines += [f"- on-policy mean g of {c}: {v:.4f}" for c, v in doses["mean_g"].items() if np.isfinite(v)]
    lines += [f"- claim: {r['claim'][:60]}...: {r['verdict']} ({r['ours']})" for r in rows]
    text = "\n".join(lines) + "\n"
    with artifacts.atomic_path(out / "reanalysis.md") as tmp:
        tmp.write_text(text)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m uarl.analysis.edition",
                                 description="the second edition's instrument on a study's records (figures untouched)")
    ap.add_argument("--profile", default="v1")
    ap.add_argument("--out", default=None)
    ap.add_argument("--n-boot", type=int, default=2000)
    args = ap.parse_args(argv)
    try:
        print(reanalyse(args.profile, args.out, args.n_boot))
    except (config.ConfigError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
