"""Reading a run's logs (apart from the trainer, ``uarl.rl.train``, which writes them).

File names and the step log's columns are declared here; readers take exactly the runs they are
given, each from its verified artifact folder or its committed record (``uarl.records``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

from uarl import artifacts, records
from uarl.rl.competence import run_evaluations
from uarl.rl.schedule import scored  # noqa: F401 - which steps the estimator scored (one rule)

EPISODES, COLLISIONS, STATE, PROGRESS = "episodes.csv", "collisions.csv", "state.json", "progress.json"
DIAGNOSTICS, STEPS = "diagnostics.csv", "steps.parquet"
EVALUATION = "evaluation.csv"
"""The final policy on the fixed evaluation episodes (``uarl.rl.competence``; runs with ``run.eval_episodes_per_map`` > 0)."""
STEP_COLUMNS = {  # column -> (dtype, decimals kept; None: all of float32)
    "step": ("int32", None), "episode": ("int32", None), "env": ("int8", None), "t": ("int16", None),
    "speed": ("float32", 3), "throttle": ("float32", 4), "steering": ("float32", 4), "g": ("float32", None),
    "signal": ("float32", None), "r_task": ("float32", None), "c_coll": ("float32", 3), "c_risk": ("float32", None),
    "reward": ("float32", None), "gap": ("float32", 2), "ttc": ("float32", 2), "lateral_offset": ("float32", 3),
    "distance": ("float32", 2), "crashed": ("bool", None), "off_road": ("bool", None), "termination": ("str", None),
}
CHECKPOINT_DIR = "checkpoint"


def write_steps(table, path: Path) -> None:
    """``steps.parquet``: zstd-compressed, no timestamps in the file (same rows, same bytes)."""
    import pyarrow.parquet as pq

    with artifacts.atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd", compression_level=9, use_dictionary=["termination"], write_statistics=False)


def read_steps(path: str | os.PathLike, n_rows: int | None = None) -> dict[str, list]:
    """A step log back as columns (the first ``n_rows`` only: a resumed run's checkpointed rows)."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    if n_rows is not None:
        table = table.slice(0, n_rows)
    return {c: table.column(c).to_pylist() if c == "termination" else table.column(c).to_numpy().tolist() for c in STEP_COLUMNS}


def load_logs(runs: list) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Episodes and collisions of exactly these runs (each verified; a missing one is an error).

    A run's logs come from its artifact folder, or, where that is absent, from its committed
    record of the same identity (``uarl.records``: logs and manifest, no model)."""
    dirs = log_dirs(runs)
    episodes = pd.concat([pd.read_csv(d / EPISODES) for d in dirs], ignore_index=True)
    collisions = pd.concat([pd.read_csv(d / COLLISIONS) for d in dirs], ignore_index=True)
    return episodes, collisions


def recording_scored(rec: dict, every: int) -> np.ndarray:
    """``scored`` for the frames of one recorded episode (``recorded/ep_*.npz``): by the episode's own clock, or the
    vector env's where the recording holds ``vector_step`` (the aligned schedule)."""
    n = len(rec["signal"])
    return scored(np.arange(n), np.arange(n) == n - 1, every, rec.get("vector_step"))


def load_steps(runs: list, columns: list[str] | None = None) -> pd.DataFrame:
    """The per-step logs of exactly these runs, with ``condition`` and ``seed`` columns, and
    ``scored`` (derived: did the estimator score this step, ``scored``) where ``t`` is read."""
    import pyarrow.parquet as pq

    frames = []
    for r, d in zip(runs, log_dirs(runs)):
        df = pq.read_table(d / STEPS, columns=columns).to_pandas()
        if {"t", "episode"} <= set(df.columns):
            aligned = r.study.run.risk_schedule == "aligned" and "step" in df.columns
            df["scored"] = scored(df["t"].to_numpy(), df["t"].to_numpy() == df.groupby("episode")["t"].transform("max").to_numpy(),
                                  r.study.run.risk_every, df["step"].to_numpy() // r.study.run.n_envs if aligned else None)
        df.insert(0, "seed", np.int32(r.seed))
        df.insert(0, "condition", r.condition.name)
        frames.append(df)
    out = pd.concat(frames, ignore_index=True)
    out["condition"] = pd.Categorical(out["condition"], categories=list(dict.fromkeys(r.condition.name for r in runs)))
    return out


def load_evaluations(runs: list) -> pd.DataFrame | None:
    """The final policies' evaluation episodes (``evaluation.csv``) of these runs, with ``condition``
    and ``seed`` columns; None when no run has one (``run.eval_episodes_per_map`` 0), an error when
    only some have."""
    have = [(r, d / EVALUATION) for r, d in zip(runs, log_dirs(runs))]
    present = [(r, p) for r, p in have if p.exists()]
    if not present:
        return None
    if len(present) != len(have):
        missing = [r.name for r, p in have if not p.exists()]
        raise ValueError(f"evaluation.csv: missing for {len(missing)} of {len(have)} runs ({', '.join(missing[:5])}): "
                         "every run of one study evaluates itself or none does (run.eval_episodes_per_map)")
    return run_evaluations([(r.condition.name, p.parent) for r, p in present]).rename(columns={"policy": "condition"})


def log_dirs(runs: list) -> list[Path]:
    """Where each run's verified logs are: its committed record, else its artifact folder (``records.source``)."""
    if not runs:
        raise ValueError("no runs named: give at least one condition and one seed")
    dirs, missing = [], []
    for r in runs:
        d = records.source(r)
        (missing.append(r.name) if d is None else dirs.append(d))
    if missing:
        raise artifacts.ArtifactError(f"runs {missing} are missing or incomplete under {runs[0].artifact.root}"
                                      + (f" (and have no record under {runs[0].record_root})" if runs[0].record_root else "")
                                      + ": run notebooks/05_train with the same parameters first")
    return dirs


def load_recordings(run_dir: str | os.PathLike, risk_every: int | None = None) -> list[dict]:
    """The recorded episodes of a run; with ``risk_every``, each with ``scored`` (bool per frame)."""
    out = []
    for f in sorted((Path(run_dir) / "recorded").glob("ep_*.npz")):
        with np.load(f) as z:
            rec = {k: z[k] for k in z.files if k != "meta"}
            rec.update(json.loads(str(z["meta"])))
        if risk_every is not None:
            rec["scored"] = recording_scored(rec, risk_every)
        out.append(rec)
    return out
