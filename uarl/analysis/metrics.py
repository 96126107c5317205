"""Per-run metrics of the study's runs: what each (condition, seed) did in training.

Everything here reads the runs' logs (``episodes.csv``, ``collisions.csv``, ``steps.parquet``;
from a run's artifact folder or its committed record) and nothing else, so ``make figures``
rebuilds every number from ``results/``. Unit of analysis: one run (condition, seed).

Windows: ``all`` (every step of training), ``after_warmup`` (steps after ``learning_starts``:
the actor's own driving) and ``common_distance`` (each run up to the same driven distance,
the smallest total over the runs compared, so that no condition is credited with driving
less). Also here: whether training is long enough (``flatness``), whether a run learned to
drive (``learned_check``), the collision rate at matched speed (``speed_bin_rates``) and what
the runs cost (``cost``, from their manifests).
"""

from __future__ import annotations

import numpy as np
import pandas as pd



# --------------------------------------------------------------------------------------
# Per-run metrics
# --------------------------------------------------------------------------------------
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


# --------------------------------------------------------------------------------------
# What the runs cost
# --------------------------------------------------------------------------------------
def seeds_phrase(counts) -> str:
    """How many seeds the conditions run: ``10 seeds`` when all run as many, else ``10-40 seeds``."""
    counts = sorted(set(int(n) for n in counts))
    return f"{counts[0]} seeds" if len(counts) == 1 else f"{counts[0]}-{counts[-1]} seeds"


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
