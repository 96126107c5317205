"""The registered protocol's statistics: paired effects with the conservative interval, TOST, Holm, power.

The primary effect of a treatment on a positive per-seed metric (mean collision speed) against a
control is the ratio of their values on the same seed, reported as a relative change
``exp(mean log ratio) - 1``. Three intervals of it, side by side:

* ``t``: the paired t-interval of the mean log ratio (exact under normality of the log ratios);
* ``bca``: the bias-corrected and accelerated bootstrap (``scipy.stats.bootstrap``) of the same
  statistic, resampling seeds (pairs kept);
* ``percentile``: the percentile bootstrap (at n = 10 it covers ~91%, not 95%: reported, never
  used alone for a verdict).

A verdict uses the *conservative* interval: the union of the t and BCa intervals.
Equivalence is TOST (two one-sided paired t-tests of the mean log ratio against the margins
``log(1 - m)`` and ``log(1 + m)``); a family of secondary tests is adjusted by Holm's step-down
(hand-written: 8 lines, where statsmodels would be one more dependency for one function). The
seeds needed are computed from the noncentral t distribution (``power_paired_t``, ``seeds_for``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats as sps


def log_ratios(treat, control) -> np.ndarray:
    """Per-seed log(treatment / control); both must be positive and finite, pair by pair."""
    t, c = np.asarray(treat, dtype=float), np.asarray(control, dtype=float)
    if t.shape != c.shape or t.ndim != 1:
        raise ValueError(f"paired values: two 1-d arrays of one length, got shapes {t.shape} and {c.shape}")
    if len(t) < 3:
        raise ValueError(f"paired values: at least 3 pairs, got {len(t)}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(c)) and np.all(t > 0) and np.all(c > 0)):
        raise ValueError("paired values: every value must be finite and > 0 (a ratio of positive metrics)")
    return np.log(t / c)


def t_interval(x, level: float = 0.95) -> tuple[float, float]:
    x = np.asarray(x, dtype=float)
    n = len(x)
    half = sps.t.ppf(0.5 + level / 2, n - 1) * x.std(ddof=1) / math.sqrt(n)
    return float(x.mean() - half), float(x.mean() + half)


def bootstrap_intervals(x, level: float = 0.95, n_boot: int = 10_000, seed: int = 0) -> dict[str, tuple[float, float]]:
    """BCa and percentile bootstrap intervals of the mean of ``x`` (seeds resampled), from one RNG."""
    x = np.asarray(x, dtype=float)
    out = {}
    for method in ("BCa", "percentile"):
        r = sps.bootstrap((x,), np.mean, confidence_level=level, n_resamples=n_boot, method=method,
                          rng=np.random.default_rng(seed))
        out[method.lower()] = (float(r.confidence_interval.low), float(r.confidence_interval.high))
    return out


def tost(x, margin: float, alpha: float = 0.05) -> dict:
    """Equivalence of the mean log ratio to 0 within relative changes of ±``margin``: two one-sided
    paired t-tests; equivalent when both reject at ``alpha`` (the 1 - 2 alpha t-interval lies inside)."""
    if not 0 < margin < 1:
        raise ValueError(f"margin={margin!r}: a relative change in (0, 1)")
    x = np.asarray(x, dtype=float)
    n, m, se = len(x), x.mean(), x.std(ddof=1) / math.sqrt(len(x))
    lo, hi = math.log(1 - margin), math.log(1 + margin)
    p_lower = float(sps.t.sf((m - lo) / se, n - 1))  # H0: mean <= lo
    p_upper = float(sps.t.cdf((m - hi) / se, n - 1))  # H0: mean >= hi
    p = max(p_lower, p_upper)
    return {"margin": margin, "p_lower": p_lower, "p_upper": p_upper, "p": p, "equivalent": p < alpha,
            "interval_90": tuple(math.expm1(v) for v in t_interval(x, 1 - 2 * alpha))}


def holm(pvalues: dict[str, float], alpha: float = 0.05) -> dict[str, dict]:
    """Holm's step-down adjustment: name -> {"p", "p_holm", "reject"}."""
    names = sorted(pvalues, key=lambda k: pvalues[k])
    m, running, out = len(names), 0.0, {}
    for i, k in enumerate(names):
        running = max(running, min(1.0, (m - i) * pvalues[k]))
        out[k] = {"p": pvalues[k], "p_holm": running, "reject": running < alpha}
    return {k: out[k] for k in pvalues}


def paired_effect(treat, control, level: float = 0.95, n_boot: int = 10_000, seed: int = 0) -> dict:
    """The relative change of ``treat`` against ``control`` (paired by seed) with its t, BCa and
    percentile intervals, the conservative one (t union BCa), and the paired t-test's p-value."""
    x = log_ratios(treat, control)
    t_lo, t_hi = t_interval(x, level)
    boot = bootstrap_intervals(x, level, n_boot, seed)
    cons = (min(t_lo, boot["bca"][0]), max(t_hi, boot["bca"][1]))
    p = float(sps.ttest_1samp(x, 0.0).pvalue)
    rel = math.expm1

    return {"n": len(x), "change": rel(x.mean()), "t": (rel(t_lo), rel(t_hi)), "bca": tuple(map(rel, boot["bca"])),
            "percentile": tuple(map(rel, boot["percentile"])), "conservative": (rel(cons[0]), rel(cons[1])),
            "p_t": p, "sd_log_ratio": float(x.std(ddof=1)),
            "excludes_zero": bool(cons[0] > 0 or cons[1] < 0)}


def power_paired_t(n: int, effect: float, sd: float, alpha: float = 0.05) -> float:
    """Power of the two-sided paired t-test at ``n`` pairs for a true mean difference ``effect``
    (on the log-ratio scale) with sd ``sd`` of the differences (noncentral t)."""
    if n < 2:
        return 0.0
    df, nc = n - 1, effect / (sd / math.sqrt(n))
    crit = sps.t.ppf(1 - alpha / 2, df)
    return float(sps.nct.sf(crit, df, nc) + sps.nct.cdf(-crit, df, nc))


def power_tost(n: int, margin: float, sd: float, true_effect: float = 0.0, alpha: float = 0.05) -> float:
    """Power of TOST at ``n`` pairs (both one-sided tests reject) for a true log ratio ``true_effect``."""
    if n < 2:
        return 0.0
    df, se = n - 1, sd / math.sqrt(n)
    crit = sps.t.ppf(1 - alpha, df)
    lo, hi = math.log(1 - margin), math.log(1 + margin)
    # P(T_lower > crit and T_upper < -crit), T = (mean - bound)/se; approximated by the two one-sided powers
    p_lo = sps.nct.sf(crit, df, (true_effect - lo) / se)
    p_hi = sps.nct.cdf(-crit, df, (true_effect - hi) / se)
    return float(max(0.0, p_lo + p_hi - 1.0))


def seeds_for(power_fn, target: float = 0.8, n_max: int = 1000, **kwargs) -> int | None:
    """The smallest n >= 3 with ``power_fn(n, **kwargs) >= target`` (None: more than ``n_max``)."""
    for n in range(3, n_max + 1):
        if power_fn(n, **kwargs) >= target:
            return n
    return None


def auroc_ranks(y: np.ndarray, s: np.ndarray) -> float:
    """AUROC as the Mann-Whitney statistic on mid-ranks (``roc_auc_score``'s value, ties counting one half),
    without sklearn's per-call checks: the risk-signal study's draw bootstrap and
    07's mechanism table compute thousands (sklearn's validation cost 07 50 s at paper)."""
    y = np.asarray(y).astype(bool)
    n1 = int(y.sum())
    n0 = len(y) - n1
    if n1 == 0 or n0 == 0:
        return float("nan")
    r = sps.rankdata(s)
    return float((r[y].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))
