"""The speed penalty's dose-response: what slowing down alone buys, and each signal against it.

The dose conditions themselves (the control and the ``constant`` doses, in order) are
``uarl.analysis.conditions.dose_response``.

* ``frontier``: the model-free view: a signal's mean point against the piecewise (linear or log)
  interpolation through the dose conditions' mean points, its residual with a paired bootstrap over
  seeds; no extrapolation.
* ``dose_model``: the dose-response as a fitted model, ``log y = a + b log x`` over every seed of the
  dose conditions; a treatment's relative residual ``exp(mean_i [log y_i - a - b log x_i]) - 1`` over
  its seeds, with a t interval (residual spread and the fit's prediction error at the treatment's mean
  log x) and a BCa and a percentile bootstrap (seeds resampled within every condition, the model
  refitted each time); ``below`` when the conservative interval (t union BCa) lies below 0.
  ``dose_fit_check`` and ``speed_adjusted`` (added after the second edition's results, reported as
  post hoc) check the fit: each dose condition's own residual, and the treatment against the constant
  of its ``l_risk`` moved along the fitted slope only.
* ``positive_control``: the verdict for every condition with role ``positive_control``.
* ``on_policy_dose``: the penalty's mass on the agents' own states (mean g, risk cost per km).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats as sps

from uarl.analysis import stats
from uarl.analysis.effects import paired_values
from uarl.analysis.metrics import step_distance


# --------------------------------------------------------------------------------------
# Below the speed penalty's curve? (the interpolation through the dose means)
# --------------------------------------------------------------------------------------
FRONTIER_AXES = (("mean_speed", "damage_per_km"), ("distance_per_episode", "damage_per_km"),
                 ("mean_speed", "mean_collision_speed"))


CURVES = ("linear", "log")


def _curve_residual(x: np.ndarray, y: np.ndarray, dose_x: np.ndarray, dose_y: np.ndarray,
                    curve: str = "linear") -> tuple[float, float]:
    """(y - curve(x), curve(x)) for the treatment's mean point against the curve through the
    dose-response's mean points (sorted by x): piecewise linear in y (``linear``) or in log y
    (``log``: a chord of exp-shaped curve; less biased where the trade-off is convex, as
    damage ~ v^2 makes it); NaN outside the curve's x range."""
    xt, yt = float(np.mean(x)), float(np.mean(y))
    dx, dy = dose_x.mean(1), dose_y.mean(1)
    order = np.argsort(dx)
    dx, dy = dx[order], dy[order]
    if not (np.isfinite(xt) and np.isfinite(yt)) or not np.isfinite(dx).all() or not dx[0] <= xt <= dx[-1]:
        return np.nan, np.nan
    if curve == "log":
        if not (dy > 0).all():
            return np.nan, np.nan
        at = float(np.exp(np.interp(xt, dx, np.log(dy))))
    else:
        at = float(np.interp(xt, dx, dy))
    return yt - at, at


def _interp_rows(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """``np.interp(x[i], xp[i], fp[i])`` for every row i at once, by numpy's own rule (its segment, its
    formula, its exact hits and its NaN fallbacks), for ``xp[i, 0] <= x[i] <= xp[i, -1]`` with ``xp`` rows sorted."""
    k = xp.shape[1]
    rows = np.arange(len(x))
    j = np.clip((xp <= x[:, None]).sum(1) - 1, 0, k - 1)  # the last knot at or below x
    j1 = np.minimum(j + 1, k - 1)
    x0, x1, f0, f1 = xp[rows, j], xp[rows, j1], fp[rows, j], fp[rows, j1]
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = (f1 - f0) / (x1 - x0)
        out = slope * (x - x0) + f0
        out = np.where(np.isnan(out), slope * (x - x1) + f1, out)
    out = np.where(np.isnan(out) & (f0 == f1), f0, out)
    return np.where((j == k - 1) | (x0 == x), f0, out)


def _curve_residuals(xt: np.ndarray, yt: np.ndarray, dose_x: np.ndarray, dose_y: np.ndarray,
                     curve: str = "linear") -> np.ndarray:
    """``_curve_residual`` of every bootstrap replicate at once: ``xt``, ``yt`` (replicates,) the treatment's
    mean point, ``dose_x``, ``dose_y`` (dose conditions, replicates) theirs; (replicates, 2) of (residual,
    curve's y), NaN where ``_curve_residual`` gives NaN. The same floats (tests/test_analysis.py)."""
    order = np.argsort(dose_x.T, axis=1)
    dx, dy = np.take_along_axis(dose_x.T, order, 1), np.take_along_axis(dose_y.T, order, 1)
    ok = np.isfinite(xt) & np.isfinite(yt) & np.isfinite(dx).all(1)
    ok[ok] &= (dx[ok, 0] <= xt[ok]) & (xt[ok] <= dx[ok, -1])
    if curve == "log":
        ok &= (dy > 0).all(1)
        with np.errstate(divide="ignore", invalid="ignore"):
            at = np.exp(_interp_rows(xt[ok], dx[ok], np.log(dy[ok])))
    else:
        at = _interp_rows(xt[ok], dx[ok], dy[ok])
    out = np.full((len(xt), 2), np.nan)
    out[ok, 0], out[ok, 1] = yt[ok] - at, at
    return out


def frontier(metrics: pd.DataFrame, treatments: list[str], dose: list[str], window: str = "all",
             axes=FRONTIER_AXES, n_boot: int = 10_000, seed: int = 0, level: float = 0.95,
             curves=CURVES) -> pd.DataFrame:
    """Does a treatment sit below the pure speed penalty's trade-off curve?

    For every treatment and every (x, y) of ``axes``: the curve is the piecewise-linear line
    through the dose-response conditions' mean (x, y) over seeds (``dose``: baseline and the
    constant penalties), the treatment's point its mean (x, y); the *residual* is the treatment's
    y minus the curve's y at the treatment's x (negative: below the curve, i.e. less y than a
    speed penalty that drives the same x). Seeds are resampled jointly for every condition
    (the paired bootstrap: seed k of every condition shares its warm-up, traffic and starts) for
    a percentile CI of the residual and of the relative residual, and P(below) = the share of
    bootstrap replicates with a negative residual. Only seeds that every condition involved has
    are used. A treatment whose mean x lies outside the curve's range gets NaN (no extrapolation);
    ``inside`` is the share of replicates where it lies inside. Each ``curves`` entry is one
    interpolation (``_curve_residual``); a chord through a convex trade-off lies above it, so the
    linear curve flatters every treatment between two doses: read it beside ``log`` and beside
    the ``untrained`` control, which carries no information about collisions.
    """
    m = metrics[metrics["window"] == window]
    rows = []
    rng = np.random.default_rng(seed)
    a = (1 - level) / 2
    nan_fields = dict.fromkeys(["x_treatment", "y_treatment", "y_curve", "residual", "residual_ci_low",
                                "residual_ci_high", "relative_residual", "relative_ci_low", "relative_ci_high",
                                "p_below", "inside"], np.nan)

    def quantiles(v):
        return tuple(float(t) for t in np.quantile(v, [a, 1 - a])) if len(v) else (np.nan, np.nan)

    for treat in treatments:
        conds = [treat] + list(dose)
        present = [set(m.loc[m["condition"] == c, "seed"]) for c in conds]
        seeds = sorted(set.intersection(*present)) if all(present) else []
        usable = len(seeds) >= 2 and len(dose) >= 2
        idx = rng.integers(len(seeds), size=(n_boot, len(seeds))) if usable else None
        by_cond = {c: m[m["condition"] == c].set_index("seed").loc[seeds] for c in conds} if usable else {}
        for xname, yname in axes:
            if usable:
                X, Y = (np.array([by_cond[c][name].to_numpy(float) for c in conds]) for name in (xname, yname))
                # every replicate's mean point of every condition (conditions x replicates); the treatment's
                # from a 2-d and the doses' from a 3-d array, as the 1-d and 2-d means of the per-replicate
                # loop summed them (numpy's pairwise sum groups a 3-d row's terms otherwise than a 1-d array's)
                Xb = np.vstack([X[0][idx].mean(-1), X[1:][:, idx].mean(-1)])
                Yb = np.vstack([Y[0][idx].mean(-1), Y[1:][:, idx].mean(-1)])
            for curve in curves:
                row = {"treatment": treat, "x": xname, "y": yname, "curve": curve, "window": window,
                       "seeds": len(seeds), "dose_response": ",".join(dose)}
                if not usable:
                    rows.append({**row, **nan_fields})
                    continue
                res, at = _curve_residual(X[0], Y[0], X[1:], Y[1:], curve)
                reps = _curve_residuals(Xb[0], Yb[0], Xb[1:], Yb[1:], curve)
                ok = np.isfinite(reps[:, 0])
                with np.errstate(divide="ignore", invalid="ignore"):  # a curve with no damage: no relative residual
                    r, rel = reps[ok, 0], reps[ok, 0] / reps[ok, 1]
                (lo, hi), (rlo, rhi) = quantiles(r), quantiles(rel[np.isfinite(rel)])
                rows.append({**row, "x_treatment": float(X[0].mean()), "y_treatment": float(Y[0].mean()),
                             "y_curve": at, "residual": res, "residual_ci_low": lo, "residual_ci_high": hi,
                             "relative_residual": res / at if np.isfinite(res) and at != 0 else np.nan,
                             "relative_ci_low": rlo, "relative_ci_high": rhi,
                             "p_below": float((r < 0).mean()) if len(r) else np.nan, "inside": float(ok.mean())})
    return pd.DataFrame(rows)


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


def _pct(v) -> str:
    return f"{v:+.1%}" if v is not None and np.isfinite(v) else "n/a"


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
# The doses on the agents' own states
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

    keep = ("condition", "seed", "episode", "distance", "step", "scored", "g", "c_risk", "speed")
    s = steps[[c for c in keep if c in steps.columns]].copy()  # the columns read here: the same values, a smaller copy
    s["dist_step"] = step_distance(s)
    rows = []
    for (cond, seed), d in s.groupby(["condition", "seed"], observed=True):
        rows.append({"condition": cond, "seed": int(seed), "mean_g": on_policy_g(d, learning_starts),
                     "risk_cost_per_km": float(d["c_risk"].sum() / (d["dist_step"].sum() / 1000.0)),
                     "mean_speed": float(d["speed"].mean())})
    return pd.DataFrame(rows)
