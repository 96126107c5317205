"""The second edition's pilot: on-policy doses and the paired spread that sizes the study.

A pilot is a committed file ``results/pilot/rounds/<name>.yaml``::

    profile: paper                      # the study it prepares (its agent, scenario and conditions)
    seeds: [200, 201, 202]              # >= 200: neither the study's (0-99) nor the tuning's (100-199)
    conditions: [uncertainty_aware, constant, oracle]   # conditions of that profile, by name
    overrides: {}                       # e.g. the doses being checked

Its runs are the profile's own runs (``uarl.rl.train.run``: same identity and logs) on the pilot's
seeds, built under ``build/pilot/rl`` and recorded under ``results/pilot/runs`` as they finish.
``summary`` gives, per condition, the **on-policy mean g** (the mean risk factor over the scored
states the agent itself visited after ``learning_starts``; the dose a placebo must match) and,
per pair of conditions, the **paired spread**: the sd over seeds of log(a / b) of the primary
metric (mean collision speed), from which ``uarl.analysis.prereg`` computes the seeds.

    python -m uarl.procedures.pilot run doses       # train what has no record
    python -m uarl.procedures.pilot summary doses   # results/pilot/<name>_summary.{csv,md}
"""

from __future__ import annotations

import argparse
import math
import sys
from types import SimpleNamespace

import numpy as np
import pandas as pd
import yaml

from uarl import artifacts, config, pipeline, records
from uarl.analysis import metrics
from uarl.paths import BUILD, ROOT
from uarl.procedures import USER_ERRORS, failed
from uarl.rl import fanout, logs
from uarl.stages import Stages

PILOT = ROOT / "results" / "pilot"
ROUNDS = PILOT / "rounds"
RUNS = PILOT / "runs"
MIN_SEED = 200


def load(name: str) -> dict:
    path = ROUNDS / f"{name}.yaml"
    if not path.exists():
        raise ValueError(f"pilot={name!r}: no {path}; known pilots: {sorted(p.stem for p in ROUNDS.glob('*.yaml'))}")
    spec = yaml.load(path.read_text(), Loader=config._UniqueKeyLoader) or {}
    allowed = {"profile", "seeds", "conditions", "overrides", "note"}
    if not isinstance(spec, dict) or set(spec) - allowed or not {"profile", "seeds", "conditions"} <= set(spec):
        raise ValueError(f"{path}: a mapping with keys profile, seeds, conditions (and overrides, note); got "
                         f"{sorted(spec) if isinstance(spec, dict) else spec!r}")
    seeds = spec["seeds"]
    if not seeds or any(not isinstance(s, int) or isinstance(s, bool) or s < MIN_SEED for s in seeds):
        raise ValueError(f"{path}: seeds={seeds!r}: give integer seeds >= {MIN_SEED} (disjoint from the study's and the tuning's)")
    study = study_of(spec, str(path))
    known = [c.name for c in study.conditions]
    if not spec["conditions"] or any(c not in known for c in spec["conditions"]):
        raise ValueError(f"{path}: conditions={spec['conditions']!r}: give conditions of profile {spec['profile']!r}: {known}")
    return {"path": path, **spec}


def study_of(spec: dict, source: str = "pilot"):
    try:
        full = config.load(spec["profile"], dict(spec.get("overrides") or {}))
    except config.ConfigError as e:
        raise config.ConfigError(f"{source}: {e}") from None
    return full


def specs_of(spec: dict, require_clean: bool = True) -> list:
    """The pilot's runs: the named conditions of the profile on the pilot's seeds."""
    stages = Stages(spec["profile"], dict(spec.get("overrides") or {}))
    study = _pilot_study(stages.study, spec)
    needs_calib = any("calibration" in pipeline.input_names(c, study.algo.encoder) for c in study.conditions)
    return pipeline.specs(study, _paths(require_clean), stages.il, stages.calib if needs_calib else None)


def _paths(require_clean: bool = True) -> SimpleNamespace:
    return SimpleNamespace(profile="pilot", rl=BUILD / "pilot" / "rl", records=RUNS, require_clean=require_clean)


def _pilot_study(study, spec: dict):
    """The profile's study reduced to the pilot's conditions, each on the pilot's seeds."""
    keep = [c.model_copy(update={"seeds": None}) for c in study.conditions if c.name in spec["conditions"]]
    return study.model_copy(update={"conditions": tuple(keep), "run": study.run.model_copy(update={"seeds": tuple(spec["seeds"])})})


def recorded_specs(spec: dict) -> list:
    """The pilot's runs that have a committed record, from the records alone (no build folder)."""
    return records.some_recorded_specs(_pilot_study(study_of(spec), spec), _paths(False))


def run(name: str, workers: int = 0) -> None:
    runs = specs_of(load(name))
    todo = records.plan(runs)
    print(f"pilot {name}: {len(runs)} runs, {len(runs) - len(todo)} recorded, {len(todo)} to train")
    fanout.train_and_record(todo, runs, workers=workers)


def summary(name: str) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per condition: seeds, on-policy mean g (mean and sd over seeds), mean collision speed; per pair:
    the paired spread of log(a / b) of the mean collision speed."""
    from uarl.analysis.dose import on_policy_g
    spec = load(name)
    runs = recorded_specs(spec)
    if not runs:
        raise ValueError(f"pilot {name}: no recorded run under {RUNS} (python -m uarl.procedures.pilot run {name})")
    ls = runs[0].study.algo.learning_starts
    rows, metric = [], {}
    for r in runs:
        steps = logs.load_steps([r])
        g = on_policy_g(steps, ls) if r.condition.risk is not None else math.nan
        m = metrics.per_seed_metrics(steps, ls)
        v = float(m[m["window"] == "all"]["mean_collision_speed"].iloc[0])
        metric[(r.condition.name, r.seed)] = v
        rows.append({"condition": r.condition.name, "seed": r.seed, "on_policy_g": g, "mean_collision_speed": v})
    per_seed = pd.DataFrame(rows)
    per_cond = per_seed.groupby("condition", sort=False).agg(
        seeds=("seed", "nunique"), on_policy_g=("on_policy_g", "mean"), on_policy_g_sd=("on_policy_g", "std"),
        mean_collision_speed=("mean_collision_speed", "mean")).reset_index()
    pairs = []
    names = list(per_cond["condition"])
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            common = sorted({s for c, s in metric if c == a} & {s for c, s in metric if c == b})
            x = np.array([math.log(metric[(a, s)] / metric[(b, s)]) for s in common
                          if metric[(a, s)] > 0 and metric[(b, s)] > 0 and np.isfinite(metric[(a, s)] / metric[(b, s)])])
            pairs.append({"a": a, "b": b, "paired_seeds": len(x), "mean_log_ratio": x.mean() if len(x) else math.nan,
                          "sd_log_ratio": x.std(ddof=1) if len(x) > 1 else math.nan})
    return per_cond, pd.DataFrame(pairs)


FIRST_STUDY_SD = 0.158
"""The first study's paired spread, sd over its 10 seeds of log(uncertainty_aware / constant) of the mean
collision speed: the floor of the spread the seeds are planned for (3 pilot seeds estimate it poorly)."""


def suggest(per_cond: pd.DataFrame, pairs: pd.DataFrame, study, treatment: str = "uncertainty_aware",
            placebo: str = "constant", positive: str = "oracle", floor_sd: float = FIRST_STUDY_SD) -> dict:
    """What the pilot says to write into the profile: the placebo's g (the treatment's on-policy mean g),
    the positive control's gain (rescaled so that its on-policy mean g is that g: the oracle's g is linear
    in its gain) and the spread the seeds are planned for (the pilot's, at least ``floor_sd``)."""
    c = per_cond.set_index("condition")
    by = {k.name: k for k in study.conditions}
    out: dict = {}
    if treatment in c.index and np.isfinite(c.loc[treatment, "on_policy_g"]):
        out["constant_g"] = float(c.loc[treatment, "on_policy_g"])
    if positive in c.index and "constant_g" in out and np.isfinite(c.loc[positive, "on_policy_g"]) and c.loc[positive, "on_policy_g"] > 0:
        gain = float(by[positive].risk.params.get("gain", 1.0)) if positive in by else 1.0
        out["oracle_gain"] = gain * out["constant_g"] / float(c.loc[positive, "on_policy_g"])
    p = pairs[((pairs["a"] == treatment) & (pairs["b"] == placebo)) | ((pairs["a"] == placebo) & (pairs["b"] == treatment))]
    sd = float(p["sd_log_ratio"].iloc[0]) if len(p) and np.isfinite(p["sd_log_ratio"].iloc[0]) else math.nan
    out["pilot_sd"] = sd
    out["pilot_sd_log_ratio"] = max(sd, floor_sd) if np.isfinite(sd) else floor_sd
    out["sd_source"] = "pilot" if np.isfinite(sd) and sd >= floor_sd else "the first study's (floor)"
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m uarl.procedures.pilot", description=__doc__.split("\n")[0])
    ap.add_argument("cmd", choices=["run", "summary"])
    ap.add_argument("name")
    ap.add_argument("--workers", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        if args.cmd == "run":
            run(args.name, args.workers)
        per_cond, pairs = summary(args.name)
        artifacts.write_table(per_cond.set_index("condition"), PILOT, f"{args.name}_summary")
        artifacts.write_table(pairs.set_index(["a", "b"]), PILOT, f"{args.name}_pairs")
        print(per_cond.to_string(index=False))
        print(pairs.to_string(index=False))
        print("suggested for the profile:", suggest(per_cond, pairs, study_of(load(args.name))))
    except USER_ERRORS as e:
        return failed(e)
    return 0


if __name__ == "__main__":
    sys.exit(main())
