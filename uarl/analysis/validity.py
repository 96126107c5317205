"""The risk-signal validity study's computation: does a signal predict a collision (or leaving the road) soon?

On the states that ``uarl.procedures.risk_study`` rolled out (every state a policy acted in, with every
estimator's signal and the simulator's ground truth): the labels (``collision`` / ``off_road`` within k
steps: the episode ends that way and T - t <= k), each signal's AUROC and AUPRC alone (larger = riskier; gap
and time to collision negated) with episode-cluster bootstrap 95% intervals (whole episodes resampled), the
AUROC gain of adding a signal to a logistic model on speed, gap and lateral offset (out-of-fold by episode),
the draws' differences and the rank correlations. Pure tables in, tables out: no simulator, no network.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from uarl.analysis.stats import auroc_ranks  # noqa: F401 - the rank AUROC the tables use, re-exported

GROUND_TRUTH = ("speed", "gap", "ttc", "lateral_offset")
"""Signals from the simulator, evaluated beside the image-based estimators."""
CLIP = {"gap": 100.0, "ttc": 100.0}
"""'Nothing ahead' (inf) becomes this (m, s) in scores and features."""


def add_labels(rows: pd.DataFrame, horizons) -> pd.DataFrame:
    rows = rows.copy()
    for outcome, end in (("collision", "collision"), ("off_road", "off_road")):
        for k in horizons:
            rows[f"{outcome}_{k}"] = ((rows["termination"] == end) & (rows["steps_to_end"] <= k)).astype(int)
    return rows


def draw_table(rows: pd.DataFrame, draws: dict[str, np.ndarray], horizons, folds: int | None = None) -> pd.DataFrame:
    """One row per stochastic signal x outcome x k (all states): its AUROC over the draws (mean, sd, range), the
    mean Spearman correlation between two draws on the same states (how alike two draws order them), and with
    ``folds``, its AUROC gain over speed + gap + lateral offset (``logistic_gain``'s point estimate) per draw
    (mean, sd)."""
    from scipy.stats import spearmanr

    groups = rows["episode_id"].to_numpy()
    folds = min(folds, len(np.unique(groups))) if folds else None
    base = _features(rows)
    out = []
    for outcome in ("collision", "off_road"):
        for k in horizons:
            y = rows[f"{outcome}_{k}"].to_numpy()
            fit = folds is not None and folds >= 2 and 0 < y.sum() < len(y)
            p0 = _oof(base, y, groups, folds) if fit else None
            for name, D in draws.items():
                K = len(D)
                a = np.array([auroc_ranks(y, D[d]) for d in range(K)])
                row = {"signal": name, "outcome": outcome, "k": k, "draws": K, "auroc_mean": float(np.mean(a)),
                       "auroc_sd": float(np.std(a, ddof=1)) if K > 1 else float("nan"),
                       "auroc_min": float(np.min(a)), "auroc_max": float(np.max(a))}
                if folds is not None:
                    gains = []
                    for d in range(K) if fit else ():
                        p1, ok = _oof_with(base, D[d], y, groups, folds, p0)
                        gains.append(_auc(y[ok], p1[ok]) - _auc(y[ok], p0[ok]))
                    row["gain_mean"] = float(np.mean(gains)) if gains else float("nan")
                    row["gain_sd"] = float(np.std(gains, ddof=1)) if len(gains) > 1 else float("nan")
                out.append(row)
    rho = {n: [spearmanr(D[i], D[j]).statistic for i in range(len(D)) for j in range(i + 1, len(D))] for n, D in draws.items()}
    frame = pd.DataFrame(out)
    if len(frame):
        frame["spearman_between_draws"] = [float(np.mean(rho[n])) if rho[n] else float("nan") for n in frame["signal"]]
        frame["positives"] = [int(rows[f"{o}_{k}"].sum()) for o, k in zip(frame["outcome"], frame["k"])]
        frame["states"] = len(rows)
    return frame.sort_values(["signal", "outcome", "k"], kind="stable").reset_index(drop=True)


def draw_difference(rows: pd.DataFrame, draws: dict[str, np.ndarray], horizons, n_boot: int, seed: int,
                    reference: str | None = None) -> pd.DataFrame:
    """Each stochastic signal's draw-averaged AUROC minus ``reference``'s (default: the first one), with a 95%
    interval from a two-level bootstrap: whole episodes resampled, and each signal's draws resampled with
    replacement (so the masks' noise is in the interval, not only the states'). Percentile interval of
    ``n_boot`` replicates; NaN where a resample has no positive."""
    if not draws:
        return pd.DataFrame()
    reference = reference if reference is not None else next(iter(draws))
    if reference not in draws:
        raise ValueError(f"reference={reference!r}: not a stochastic signal with draws; allowed {sorted(draws)}")
    clusters = _Clusters.of(rows["episode_id"].to_numpy())
    out = []
    for outcome in ("collision", "off_road"):
        for k in horizons:
            y = rows[f"{outcome}_{k}"].to_numpy()
            rng = np.random.default_rng([seed, k, outcome == "collision", 0xD4])
            boots = [clusters.resample(rng) for _ in range(n_boot)]
            auc = {n: np.array([[auroc_ranks(y[b], D[d][b]) for d in range(len(D))] for b in boots]) for n, D in draws.items()}
            point = {n: float(np.mean([auroc_ranks(y, d) for d in D])) for n, D in draws.items()}
            pick = {n: rng.integers(len(D), size=(n_boot, len(D))) for n, D in draws.items()}
            mean_rep = {n: np.take_along_axis(auc[n], pick[n], axis=1).mean(1) for n in draws}
            for name in draws:
                if name == reference:
                    continue
                lo, hi = _ci(list(mean_rep[name] - mean_rep[reference]))
                out.append({"signal": name, "vs": reference, "outcome": outcome, "k": k, "draws": len(draws[name]),
                            "draws_vs": len(draws[reference]), "auroc": point[name], "auroc_vs": point[reference],
                            "diff": point[name] - point[reference], "diff_lo": lo, "diff_hi": hi})
    return pd.DataFrame(out)


def scores(rows: pd.DataFrame, signals: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Each signal as a score where larger = riskier."""
    out = {name: np.asarray(v, dtype=np.float64) for name, v in signals.items()}
    out["speed"] = rows["speed"].to_numpy(float)
    out["gap"] = -np.minimum(rows["gap"].to_numpy(float), CLIP["gap"])
    out["ttc"] = -np.minimum(rows["ttc"].to_numpy(float), CLIP["ttc"])
    out["lateral_offset"] = np.abs(rows["lateral_offset"].to_numpy(float))
    return out


@dataclass
class _Clusters:
    index: list[np.ndarray]

    @classmethod
    def of(cls, episode_id: np.ndarray) -> "_Clusters":
        order = np.argsort(episode_id, kind="stable")
        _, starts = np.unique(episode_id[order], return_index=True)
        return cls(np.split(order, starts[1:]))

    def resample(self, rng: np.random.Generator) -> np.ndarray:
        pick = rng.integers(len(self.index), size=len(self.index))
        return np.concatenate([self.index[i] for i in pick])


def _auc(y, s) -> float:
    from sklearn.metrics import roc_auc_score

    return float(roc_auc_score(y, s)) if 0 < y.sum() < len(y) else float("nan")


def _ap(y, s) -> float:
    from sklearn.metrics import average_precision_score

    return float(average_precision_score(y, s)) if 0 < y.sum() < len(y) else float("nan")


def _ci(reps: list[float]) -> tuple[float, float]:
    r = np.asarray(reps, dtype=float)
    r = r[np.isfinite(r)]
    return (float(np.quantile(r, 0.025)), float(np.quantile(r, 0.975))) if len(r) >= 10 else (np.nan, np.nan)


def auroc_table(rows: pd.DataFrame, score: dict[str, np.ndarray], horizons, n_boot: int, seed: int,
                cost: dict[str, float], subsets: dict[str, np.ndarray]) -> pd.DataFrame:
    """One row per subset x signal x outcome x k: AUROC with its cluster-bootstrap CI, AUPRC, cost."""
    out = []
    for subset, mask in subsets.items():
        sub = rows[mask]
        clusters = _Clusters.of(sub["episode_id"].to_numpy())
        for outcome in ("collision", "off_road"):
            for k in horizons:
                y = sub[f"{outcome}_{k}"].to_numpy()
                rng = np.random.default_rng([seed, k, outcome == "collision"])
                boots = [clusters.resample(rng) for _ in range(n_boot)]
                for name, s_all in score.items():
                    s = s_all[mask]
                    lo, hi = _ci([_auc(y[b], s[b]) for b in boots])
                    out.append({"subset": subset, "signal": name, "outcome": outcome, "k": k, "auroc": _auc(y, s),
                                "auroc_lo": lo, "auroc_hi": hi, "auprc": _ap(y, s), "base_rate": float(y.mean()),
                                "positives": int(y.sum()), "states": int(len(y)), "episodes": len(clusters.index),
                                "ms_per_state": cost.get(name, 0.0)})
    return pd.DataFrame(out)


def _features(rows: pd.DataFrame) -> np.ndarray:
    return np.column_stack([rows["speed"].to_numpy(float), np.minimum(rows["gap"].to_numpy(float), CLIP["gap"]),
                            np.abs(rows["lateral_offset"].to_numpy(float))])


def _oof(X: np.ndarray, y: np.ndarray, groups: np.ndarray, folds: int) -> np.ndarray:
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import GroupKFold
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    p = np.full(len(y), np.nan)
    for train, test in GroupKFold(n_splits=folds).split(X, y, groups):
        if y[train].min() == y[train].max():
            continue
        model = make_pipeline(StandardScaler(), LogisticRegression(max_iter=1000))
        model.fit(X[train], y[train])
        p[test] = model.predict_proba(X[test])[:, 1]
    return p


def _oof_with(base: np.ndarray, sig, y: np.ndarray, groups: np.ndarray, folds: int, p0: np.ndarray):
    """Out-of-fold predictions with ``sig`` added to the base features, and the states both models predict."""
    p1 = _oof(np.column_stack([base, np.asarray(sig, float)]), y, groups, folds)
    return p1, np.isfinite(p0) & np.isfinite(p1)


def logistic_gain(rows: pd.DataFrame, signals: dict[str, np.ndarray], horizons, folds: int, n_boot: int, seed: int) -> pd.DataFrame:
    """AUROC of speed + gap + |lateral offset| with and without each uncertainty signal (out of fold by episode)."""
    base = _features(rows)
    groups = rows["episode_id"].to_numpy()
    folds = min(folds, len(np.unique(groups)))
    clusters = _Clusters.of(groups)
    out = []
    for outcome in ("collision", "off_road"):
        for k in horizons:
            y = rows[f"{outcome}_{k}"].to_numpy()
            if not 0 < y.sum() < len(y) or folds < 2:
                for name in signals:
                    out.append({"signal": name, "outcome": outcome, "k": k, "auroc_base": np.nan, "auroc_with": np.nan,
                                "gain": np.nan, "gain_lo": np.nan, "gain_hi": np.nan})
                continue
            p0 = _oof(base, y, groups, folds)
            rng = np.random.default_rng([seed, k, 7])
            boots = [clusters.resample(rng) for _ in range(n_boot)]
            for name, sig in signals.items():
                p1, ok = _oof_with(base, sig, y, groups, folds, p0)
                a0, a1 = _auc(y[ok], p0[ok]), _auc(y[ok], p1[ok])
                reps = []
                for b in boots:
                    b = b[ok[b]]
                    reps.append(_auc(y[b], p1[b]) - _auc(y[b], p0[b]))
                lo, hi = _ci(reps)
                out.append({"signal": name, "outcome": outcome, "k": k, "auroc_base": a0, "auroc_with": a1,
                            "gain": a1 - a0, "gain_lo": lo, "gain_hi": hi})
    return pd.DataFrame(out)


def rank_correlations(rows: pd.DataFrame, signals: dict[str, np.ndarray]) -> pd.DataFrame:
    """Spearman's rank correlation of every pair of signals on the same states (image signals as
    computed; speed, gap and time to collision as scored, ``CLIP``-ed): which signals order the states
    alike (e.g. a single-pass density against MC-dropout's variance). A signal constant on these states
    has no rank: its row is NaN."""
    score = scores(rows, signals)
    return pd.DataFrame(score).corr(method="spearman")


def roc_curves(rows: pd.DataFrame, score: dict[str, np.ndarray], outcome: str, k: int) -> dict[str, tuple]:
    from sklearn.metrics import roc_curve

    y = rows[f"{outcome}_{k}"].to_numpy()
    if not 0 < y.sum() < len(y):
        return {}
    return {name: roc_curve(y, s)[:2] for name, s in score.items()}
