"""The controlled study's analysis: per-seed metrics, interval estimates, paired tests.

Everything here reads the runs' logs (``episodes.csv``, ``collisions.csv``, ``steps.parquet``;
from a run's artifact folder or its committed record) and nothing else, so ``make figures``
rebuilds every number from ``results/``.

Unit of analysis: one run (condition, seed). Every metric is computed per run, then
summarised over seeds: the mean, the IQM (interquartile mean) with a percentile bootstrap 95%
CI over seeds (one condition is one stratum: the stratified bootstrap of rliable, whose
``arch`` dependency does not import beside the pinned pandas 3), and for comparisons the
*paired* difference (seed k of every condition shares warm-up actions, traffic and starts),
its bootstrap CI over seeds, an exact paired permutation test (all 2^n sign flips;
``scipy.stats.permutation_test``) and the probability of improvement
P(X_treatment < X_control) (Mann-Whitney, ties 1/2) with its bootstrap CI.

Windows: ``all`` (every step of training), ``after_warmup`` (steps after ``learning_starts``:
the actor's own driving) and ``common_distance`` (each run up to the same driven distance,
the smallest total over the runs compared, so that no condition is credited with driving
less).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats as sps

from uarl import artifacts
from uarl.analysis import paper
from uarl.artifacts import ArtifactError, digest
from uarl.rl import logs

METRICS = {
    # name: (lower is better?, description)
    "mean_collision_speed": (True, "mean speed at impact over the run's collisions (m/s; the paper's metric)"),
    "collisions_per_km": (True, "collisions per km driven"),
    "damage_per_km": (True, "sum of v_impact^2 per km driven ((m/s)^2 / km)"),
    "distance_per_episode": (False, "mean distance per finished episode (m)"),
    "off_road_rate": (True, "fraction of episodes that end off the road"),
    "mean_speed": (None, "mean ego speed over all steps (m/s)"),
    "collisions": (True, "number of collisions"),
    "km": (None, "km driven"),
}
WINDOWS = ("all", "after_warmup", "common_distance")


# --------------------------------------------------------------------------------------
# Per-run metrics
# --------------------------------------------------------------------------------------
def step_distance(steps: pd.DataFrame) -> np.ndarray:
    """Metres driven in each step (the increase of the episode's distance along the road)."""
    d = steps["distance"].to_numpy(np.float64)
    prev = np.concatenate([[0.0], d[:-1]])
    first = np.concatenate([[True], (steps["episode"].to_numpy()[1:] != steps["episode"].to_numpy()[:-1])
                            | (steps["condition"].to_numpy()[1:] != steps["condition"].to_numpy()[:-1])
                            | (steps["seed"].to_numpy()[1:] != steps["seed"].to_numpy()[:-1])])
    prev[first] = 0.0
    return np.clip(d - prev, 0.0, None)


def _run_metrics(s: pd.DataFrame) -> dict:
    """Metrics of one run's steps (sorted by episode then t, as logged per episode)."""
    km = s["dist_step"].sum() / 1000.0
    last = s["termination"] != ""
    ends = s[last]
    crash = ends[ends["termination"] == "collision"]
    v_impact = np.sqrt(crash["c_coll"].to_numpy(np.float64))
    return {
        "mean_collision_speed": float(v_impact.mean()) if len(v_impact) else np.nan,
        "collisions_per_km": len(crash) / km if km > 0 else np.nan,
        "damage_per_km": float((v_impact ** 2).sum()) / km if km > 0 else np.nan,
        "distance_per_episode": float(ends["distance"].mean()) if len(ends) else np.nan,
        "off_road_rate": float((ends["termination"] == "off_road").mean()) if len(ends) else np.nan,
        "mean_speed": float(s["speed"].mean()) if len(s) else np.nan,
        "collisions": int(len(crash)),
        "km": float(km),
        "episodes": int(len(ends)),
    }


PER_SEED_COLUMNS = ("condition", "seed", "step", "env", "episode", "distance", "termination", "c_coll", "speed")


def per_seed_metrics(steps: pd.DataFrame, learning_starts: int) -> pd.DataFrame:
    """One row per (condition, seed, window) with every metric of ``METRICS``.

    ``steps`` is ``logs.load_steps(runs)``. ``common_distance`` cuts every run at the smallest
    total distance driven by any run in ``steps`` (whole steps, in the order they were driven).
    """
    # only the columns the metrics read: the same values in the same order, a tenth of the frame to sort and slice
    s = steps[[c for c in PER_SEED_COLUMNS if c in steps.columns]].copy()
    s["dist_step"] = step_distance(s)
    order = s.sort_values(["condition", "seed", "step", "env"], kind="stable")
    totals = order.groupby(["condition", "seed"], observed=True)["dist_step"].sum()
    common_m = float(totals.min())
    rows = []
    for (cond, seed), g in order.groupby(["condition", "seed"], observed=True, sort=False):
        # an episode counts in a window when its last step does; steps count where they are
        windows = {"all": g, "after_warmup": g[g["step"] > learning_starts],
                   "common_distance": g[g["dist_step"].cumsum() <= common_m + 1e-9]}
        for w, part in windows.items():
            rows.append({"condition": cond, "seed": int(seed), "window": w, **_run_metrics(part)})
    out = pd.DataFrame(rows)
    out.attrs["common_distance_km"] = common_m / 1000.0
    return out


def speed_bin_rates(steps: pd.DataFrame, edges) -> pd.DataFrame:
    """Per (condition, seed, ego-speed bin): km driven in the bin, collisions at an impact speed
    in the bin, and their ratio (collisions per km at that speed): the comparison at matched speed."""
    s = steps.copy()
    s["dist_step"] = step_distance(s)
    edges = np.asarray(edges, dtype=np.float64)
    s["bin"] = pd.cut(s["speed"].clip(upper=edges[-1] - 1e-9), edges, right=False)
    crash = s[s["termination"] == "collision"].copy()
    crash["bin"] = pd.cut(np.sqrt(crash["c_coll"]).clip(upper=edges[-1] - 1e-9), edges, right=False)
    km = s.groupby(["condition", "seed", "bin"], observed=False)["dist_step"].sum() / 1000.0
    n = crash.groupby(["condition", "seed", "bin"], observed=False).size()
    out = pd.DataFrame({"km": km, "collisions": n.reindex(km.index, fill_value=0)}).reset_index()
    out["collisions_per_km"] = out["collisions"] / out["km"].where(out["km"] > 0)
    out["bin"] = out["bin"].astype(str)
    return out


def flatness(episodes: pd.DataFrame, total_steps: int, window: float = 0.2) -> pd.DataFrame:
    """Per run: the fitted change of distance per episode across the last ``window`` of training,
    as a fraction of its mean there (least squares of distance on the episode's end step)."""
    rows = []
    lo = (1 - window) * total_steps
    for (cond, seed), ep in episodes.groupby(["condition", "seed"], sort=False):
        last = ep[ep["end_step"] > lo]
        if len(last) < 3:
            rows.append({"condition": cond, "seed": seed, "episodes": len(last), "mean_distance": np.nan, "relative_change": np.nan})
            continue
        slope = np.polyfit(last["end_step"].to_numpy(float), last["distance"].to_numpy(float), 1)[0]
        mean = float(last["distance"].mean())
        rows.append({"condition": cond, "seed": seed, "episodes": len(last), "mean_distance": mean,
                     "relative_change": slope * window * total_steps / mean if mean > 0 else np.nan})
    return pd.DataFrame(rows)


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
    # the mean, one vectorised statistic: the same floats as the row-by-row loop (tests/test_study.py),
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


def seeds_phrase(counts) -> str:
    """How many seeds the conditions run: ``10 seeds`` when all run as many, else ``10-40 seeds``."""
    counts = sorted(set(int(n) for n in counts))
    return f"{counts[0]} seeds" if len(counts) == 1 else f"{counts[0]}-{counts[-1]} seeds"


def matched_constant(conditions, name: str) -> str | None:
    """The ``dose`` condition (an information-free speed penalty) with the same ``l_risk`` as ``name``."""
    by = {c.name: c for c in conditions}
    me = by[name]
    for c in conditions:
        if c.kind == "dose" and c.l_risk == me.l_risk and c.name != name:
            return c.name
    return None


def dose_response(conditions) -> list[str]:
    """The pure speed-penalty conditions in order of dose: the control (``l_risk = 0``), then the ``dose`` conditions by ``l_risk``."""
    zero = [c for c in conditions if c.kind == "control"]
    const = sorted((c for c in conditions if c.kind == "dose"), key=lambda c: c.l_risk)
    return [c.name for c in zero[:1] + const]


# --------------------------------------------------------------------------------------
# Examples for Figs. 5 and 6 and the animations, chosen by stated rules
# --------------------------------------------------------------------------------------
ANIMATION_FRAMES = 80
RULES = {
    "animation": ("per condition: among its recorded training episodes (environment 0, every seed) that end in a "
                  "collision, the one with the median impact speed (the lower median; order: speed, seed, episode); "
                  f"its last {ANIMATION_FRAMES} frames"),
    "fig5": ("among the uncertainty-aware condition's recorded collision episodes, the one whose Var at the collision "
             "frame is the median (the lower median); thumbnails at 4 frames evenly spaced over its last 40"),
    "fig6": ("one state drawn at random (the study seed) from the condition's recorded frames that the estimator scored, "
             "with no other car in view and |lateral offset| < 1 m, and three drawn at random from its recorded collision "
             "frames (always scored)"),
}


def _lower_median(items: list, key) -> object:
    items = sorted(items, key=key)
    return items[(len(items) - 1) // 2] if items else None


def select_examples(runs, treatment: str | None, seed: int) -> dict[str, dict]:
    """The recorded episodes and states the figures show, by ``RULES`` (reads the runs' recordings)."""
    from uarl.scenario.sim import pixels_of_others

    recs: dict[str, list] = {}
    for r in runs:
        for rec in logs.load_recordings(r.artifact.dir, r.study.run.risk_every):
            rec.update(run=r.artifact.dir.name, key=r.artifact.key)
            recs.setdefault(r.condition.name, []).append(rec)
    out = {}
    for cond, rs in recs.items():
        crashes = [x for x in rs if x["termination"] == "collision"]
        pick = _lower_median(crashes, key=lambda x: (float(x["speed"][-1]), x["seed"], x["episode"]))
        if pick is not None:
            n = len(pick["speed"])
            cut = slice(max(0, n - ANIMATION_FRAMES), n)
            out[f"animation_{cond}"] = {**{k: (v[cut] if isinstance(v, np.ndarray) else v) for k, v in pick.items()},
                                        "rule": RULES["animation"], "first_frame": cut.start}
    if treatment in recs:
        rs = recs[treatment]
        crashes = [x for x in rs if x["termination"] == "collision" and np.isfinite(x["signal"][-1])]
        pick = _lower_median(crashes, key=lambda x: (float(x["signal"][-1]), x["seed"], x["episode"]))
        if pick is not None:
            out["fig5"] = {**pick, "rule": RULES["fig5"]}
        rng = np.random.default_rng([seed, 0xF16])
        frames = [(x, i) for x in rs for i in range(len(x["signal"])) if x["scored"][i] and np.isfinite(x["signal"][i])]
        calm = [(x, i) for x, i in frames if pixels_of_others(x["images"][i]) == 0 and abs(x["lateral_offset"][i]) < 1.0]
        ends = [(x, len(x["signal"]) - 1) for x in crashes]
        chosen = []
        if calm:
            chosen.append(("normal driving (low risk)", calm[rng.integers(len(calm))]))
        for j in rng.permutation(len(ends))[:3]:
            x, i = ends[j]
            chosen.append((f"at collision ({x['hit']})" if x["hit"] else "at collision", (x, i)))
        if chosen:
            out["fig6"] = {"images": np.stack([x["images"][i] for _, (x, i) in chosen]),
                           "signal": np.array([x["signal"][i] for _, (x, i) in chosen], dtype=np.float32),
                           "labels": [lab for lab, _ in chosen], "runs": [x["run"] for _, (x, _i) in chosen],
                           "episodes": [int(x["episode"]) for _, (x, _i) in chosen], "rule": RULES["fig6"],
                           "key": ",".join(sorted({x["key"] for _, (x, _i) in chosen}))}
    return out


def examples_home(P, overrides: dict, runs):
    """Where a study's examples live: the profile's committed folder (``results/<profile>/examples``) for the
    profile's own study; for an experiment (any override: another dropout rate, a subset of the seeds) a build
    folder named by its runs' identities, so that it never re-selects, or is checked against, the examples every
    study of the profile shares."""
    if not overrides:
        return Path(P.records).parent / "examples"
    return Path(P.root) / "examples" / digest(sorted(r.artifact.key for r in runs))[:12]


def save_examples(examples: dict[str, dict], directory) -> None:
    """One reproducible ``.npz`` per example (arrays + a JSON ``meta``), written atomically."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    for old in d.glob("*.npz"):
        if old.stem not in examples:
            old.unlink()
    for name, ex in examples.items():
        arrays = {k: v for k, v in ex.items() if isinstance(v, np.ndarray)}
        meta = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in ex.items() if not isinstance(v, np.ndarray)}
        artifacts.save_npz(d / f"{name}.npz", **arrays, meta=np.array(json.dumps(meta, sort_keys=True)))


def load_examples(directory, runs) -> dict[str, dict]:
    """The committed examples, each checked to come from one of ``runs`` (same run identity)."""
    keys = {r.artifact.key for r in runs}
    out = {}
    for f in sorted(Path(directory).glob("*.npz")):
        with np.load(f) as z:
            ex = {k: z[k] for k in z.files if k != "meta"}
            ex.update(json.loads(str(z["meta"])))
        stale = [k for k in str(ex.get("key", "")).split(",") if k not in keys]
        if stale:
            raise ArtifactError(f"{f}: comes from run(s) {stale} that are not runs of this study: re-select with the runs built")
        out[f.stem] = ex
    return out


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
# Below the speed penalty's curve? (the study's question, as one number per treatment)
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
    curve's y), NaN where ``_curve_residual`` gives NaN. The same floats (tests/test_study.py)."""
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


def answer(comp: pd.DataFrame, front: pd.DataFrame, treatment: str | None, controls, others=(), required_seeds: int = 10) -> str:
    """The study's answer in words: the primary comparison, then the position against the speed
    penalty's curve (damage per km at the same mean speed, both interpolations) of the treatment
    and of ``others`` (e.g. ``untrained``, ``oracle``), with a warning while seeds are too few."""
    if not treatment:
        return "no treatment declared (results.primary_treatment)"
    parts = primary_lines(comp, treatment, controls, required_seeds)
    f_all = front[(front["x"] == "mean_speed") & (front["y"] == "damage_per_km") & (front["window"] == "all")]
    n = int(f_all["seeds"].max()) if len(f_all) else 0
    for cond in [treatment, *others]:
        for _, f in f_all[f_all["treatment"] == cond].iterrows():
            curve = f["curve"]
            if not np.isfinite(f["residual"]):
                parts.append(f"{cond}: mean speed outside the speed penalty's curve ({curve}): no matched comparison")
                continue
            if not np.isfinite(f["relative_residual"]):
                parts.append(f"{cond}: damage per km {f['y_treatment']:.1f} against the curve's {f['y_curve']:.1f} at "
                             f"{f['x_treatment']:.2f} m/s ({curve}): no collision damage to compare, no relative change")
                continue
            verdict = ("BELOW the speed penalty's curve (the interval excludes 0)" if f["residual_ci_high"] < 0 else
                       "ABOVE the speed penalty's curve (the interval excludes 0)" if f["residual_ci_low"] > 0 else
                       "not distinguishable from the speed penalty's curve (the interval includes 0)")
            parts.append(
                f"collision damage per km of {cond} at its mean speed ({f['x_treatment']:.2f} m/s) against the pure speed "
                f"penalty's curve ({curve} interpolation): {f['y_treatment']:.1f} vs {f['y_curve']:.1f}, "
                f"{f['relative_residual']:+.1%} [95% CI {f['relative_ci_low']:+.1%}, {f['relative_ci_high']:+.1%}], "
                f"P(below) = {f['p_below']:.2f}, {int(f['seeds'])} paired seeds: {verdict}")
    if 0 < n < required_seeds:
        parts.insert(0, f"INTERIM, {n} paired seeds of the {required_seeds} the protocol asks for: with so few seeds the "
                        f"percentile bootstrap intervals are too narrow and the exact paired permutation test cannot go "
                        f"below p = {2 / 2 ** n:.2g}; no conclusion yet")
    return "\n".join(parts)


def _counted(values: pd.Series) -> str:
    """Distinct values with how many runs each: 'AMD EPYC x2 (40 runs); not recorded (24 runs)'."""
    counts = values.value_counts()
    if len(counts) == 1:
        return str(counts.index[0])
    return "; ".join(f"{k} ({n} run{'' if n == 1 else 's'})" for k, n in sorted(counts.items()))


def cost(manifests: list[dict]) -> pd.DataFrame:
    """What the runs cost, from their manifests: per condition the runs, the wall hours of their
    (last) training segment, the CPU ms per transition once updates run (median, range), how
    many were resumed from a checkpoint (their wall time is only the segment after it), and the
    commits and machines that made them."""
    rows = []
    for m in manifests:
        mach = m.get("machine") or {}
        rows.append({"condition": m["params"]["condition"]["name"] if "condition" in m["params"] else m["name"],
                     "seconds": float(m.get("seconds") or np.nan), "steps": int(m.get("steps") or 0),
                     "cpu_ms": float(m.get("cpu_ms_per_transition") or np.nan), "resumed": m.get("resumed_from") is not None,
                     "commit": str(m.get("git_commit", ""))[:7],
                     "machine": f"{mach['cpu']} x{mach['cores']}" if mach else "not recorded"})
    df = pd.DataFrame(rows)
    if df.empty:
        return pd.DataFrame(columns=["runs", "transitions", "wall_hours", "cpu_ms_per_transition", "cpu_ms_min", "cpu_ms_max",
                                     "resumed", "commits", "machines"])
    g = df.groupby("condition", sort=False)
    out = pd.DataFrame({"runs": g.size(), "transitions": g["steps"].sum(), "wall_hours": g["seconds"].sum() / 3600,
                        "cpu_ms_per_transition": g["cpu_ms"].median(), "cpu_ms_min": g["cpu_ms"].min(),
                        "cpu_ms_max": g["cpu_ms"].max(), "resumed": g["resumed"].sum(),
                        "commits": g["commit"].agg(lambda v: ",".join(sorted(set(v)))),
                        "machines": g["machine"].agg(_counted)})
    out.loc["all"] = [int(out["runs"].sum()), int(out["transitions"].sum()), out["wall_hours"].sum(), df["cpu_ms"].median(),
                      df["cpu_ms"].min(), df["cpu_ms"].max(), int(out["resumed"].sum()),
                      ",".join(sorted(set(df["commit"]))), _counted(df["machine"])]
    out.index.name = "condition"
    return out


def learned_check(episodes: pd.DataFrame, random_ref: pd.DataFrame, total_steps: int, bar: float = 3.0) -> pd.DataFrame:
    """Per run: mean distance per episode in the last tenth of training against ``bar`` x the random policy's."""
    rows = []
    ref = float(random_ref["distance"].mean())
    for (cond, s), ep in episodes.groupby(["condition", "seed"], sort=False):
        last = ep[ep["end_step"] > 0.9 * total_steps]
        rows.append({"condition": cond, "seed": s, "episodes": len(ep), "last_tenth_episodes": len(last),
                     "last_tenth_mean_distance": last["distance"].mean(), "random_mean_distance": ref})
    out = pd.DataFrame(rows)
    out["ratio_to_random"] = out["last_tenth_mean_distance"] / ref
    out["learned_to_drive"] = out["ratio_to_random"] >= bar
    return out
