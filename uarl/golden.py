"""Golden runs: the check that keeps the declared behaviour versions (``uarl.behaviour``) honest.

A few short RL runs at smoke scale (a tiny IL network made from a seed, a few hundred
transitions past ``learning_starts``) are committed as logs only under
``tests/golden/<machine kind>/<case>/``: ``steps.parquet``, ``episodes.csv``,
``collisions.csv``, ``diagnostics.csv`` and ``golden.json`` (the run's parameters and the
behaviour versions it was made with). ``make test`` re-trains each one from scratch with the
recorded parameters and compares every column of every file exactly (``replay``):

* same logs: the code still does what the records say (whatever was refactored);
* other logs, same declared versions: an *undeclared* behaviour change. The message names
  the components that the differing runs use and the passing ones do not: bump the one you
  changed in ``uarl/behaviour.py``, then refresh the goldens;
* other logs after a version bump: a declared change; refresh the goldens
  (``python -m uarl.golden write``) in the same commit.

The simulator and torch's kernels are not bit-identical across CPU kinds (Intel Xeon, AMD
EPYC: ``machine_kind``), so goldens are kept per kind. On a kind without goldens the replay
compares the warm-up steps (before ``learning_starts``: random actions, so physics, camera,
estimator and reward alone) within a relative tolerance and reports whether the logs also
agreed bit for bit.

    python -m uarl.golden write     # (re)write the goldens of this machine's kind (or: write CASE ...)
    python -m uarl.golden check     # replay them here and report
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
from tqdm import tqdm

from uarl import artifacts, behaviour, config, pipeline
from uarl.artifacts import Artifact
from uarl.config import EDITION2_NUMERICS, ILConfig
from uarl.paths import ROOT
from uarl.risk import estimators as risk
from uarl.rl import train as rl

GOLDEN = ROOT / "tests" / "golden"
LOGS = ("steps.parquet", "episodes.csv", "collisions.csv", "diagnostics.csv")
OPTIONAL_LOGS = ("evaluation.csv",)
"""Compared where the golden run has them (runs with ``run.eval_episodes_per_map`` > 0)."""
SEED = 5

STUDY = {
    "env": {"obstacles": 12, "obstacle_min_gap": 8.0},  # close parked cars: collisions in a few hundred steps
    "algo": {"buffer_size": 1000, "learning_starts": 100, "batch_size": 16, "net_arch": [16], "encoder": "il_features",
             **EDITION2_NUMERICS["algo"]},
    "run": {"total_steps": 400, "n_envs": 2, "duration": 8.0, "checkpoint_every": 10_000, "record_every": 1_000,
            "max_recorded": 0, "diagnostics_every": 100, "seeds": [SEED], **EDITION2_NUMERICS["run"]},
}
"""The goldens' study (on top of the defaults of ``uarl.config``, at the second edition's numerics: eager
float32 features, the episode schedule; bf16 and compiled code are not bit-reproducible across CPUs)."""

CASES = {
    "baseline": {"name": "baseline"},
    "uncertainty_aware": {"name": "uncertainty_aware", "l_risk": 0.05, "risk": {"estimator": "mc_dropout", "params": {"N": 4}}},
    "constant": {"name": "constant", "l_risk": 0.05, "risk": {"estimator": "constant"}},
    "oracle": {"name": "oracle", "l_risk": 0.05, "risk": {"estimator": "oracle"}},
    "td3": {"name": "baseline"},
    "sac_aware": {"name": "uncertainty_aware", "l_risk": 0.05, "risk": {"estimator": "mc_dropout", "params": {"N": 4, "fold_bn": True}}},
    "crn_aware": {"name": "uncertainty_aware", "l_risk": 0.05, "risk": {"estimator": "mc_dropout", "params": {"N": 4}}},
    "demos": {"name": "baseline"},
}
"""Golden case -> its condition; together they exercise every component of an RL run."""
CASE_STUDY = {
    "td3": {"algo": {"name": "td3", "previous_action": True}, "run": {"eval_episodes_per_map": 1}},
    "sac_aware": {"algo": {"name": "sac"}, "run": {"risk_schedule": "aligned"}},
    "crn_aware": {"run": {"common_random_numbers": True}},
    "demos": {"algo": {"encoder": "privileged", "history": 2,
                       "demonstrations": {"data": {"transitions": 200}, "clone_epochs": 5, "critic_warmup": 20, "share": 0.5,
                                          "bc_weight": 2.5, "q_filter": True}},
              "perception": {"affordances": "lane"}},
}
NATIVE_ONLY = ("demos",)
"""Cases compared only on a machine kind with their own golden: their warm-up is the cloned actor's, not random
actions, so another kind's rounding (6th digit) is amplified by the cloning before the first step; on another
kind they are reported as not replayed."""
"""Golden case -> what its study sets beside ``STUDY`` (the other algorithms and options)."""


def case_study(case: str) -> dict:
    out = json.loads(json.dumps(STUDY))
    for section, values in CASE_STUDY.get(case, {}).items():
        out[section] = {**out.get(section, {}), **values}
    return out


def machine_kind() -> str:
    """CPU vendor and the vector extensions that change floating-point results (e.g.
    ``GenuineIntel-avx2-avx512f``); ``UARL_MACHINE_KIND`` overrides it (tests of the cross-kind check)."""
    if os.environ.get("UARL_MACHINE_KIND"):
        return os.environ["UARL_MACHINE_KIND"]
    vendor, flags = "unknown", set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("vendor_id"):
                vendor = line.split(":", 1)[1].strip()
            elif line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                break
    except OSError:
        pass
    return "-".join([vendor or platform.machine(), *[f for f in ("avx2", "avx512f", "amx_bf16") if f in flags]])


def tiny_il(d: Path, members: int = 2, image_size: int = 64, seed: int = 0) -> Path:
    """A real IL artifact's files from a seed, without data or training: ``members`` tiny
    networks (width 8) and a risk calibration on random images (in ``d/calibration``)."""
    import torch

    from uarl.imitation import train as imitation
    from uarl.imitation.model import ResNet18Dropout

    d.mkdir(parents=True, exist_ok=True)
    cfg = ILConfig(width=8)
    for k in range(members):
        torch.manual_seed(seed + k)
        imitation.save_checkpoint(ResNet18Dropout(0.3, width=8, image_size=image_size), cfg, d / imitation.member_file(k), seed=k)
    model = imitation.load_member(d, 0)[0]
    images = (np.random.default_rng(seed).random((12, 3, image_size, image_size)) * 255).astype(np.uint8)
    cal = d / "calibration"
    cal.mkdir(exist_ok=True)
    info, bank = risk.calibrate(model, images, 0.3, 6, untrained_seed=123)
    artifacts.write_json(cal / risk.CALIBRATION, info)
    artifacts.save_npz(cal / risk.BANK, g=bank)
    return d


def _inputs(work: Path):
    il = Artifact(root=work / "il", name="il", kind="imitation", params={"seed": 0}, behaviour=behaviour.versions(["il_network"]))
    il.ensure(lambda d: tiny_il(d, members=1) and None)
    cal = Artifact(root=work / "cal", name="calibration", kind="risk_calibration", params={"seed": 0})
    cal.ensure(lambda d: [shutil.copy(f, d) for f in (il.dir / "calibration").iterdir()])
    return il, cal


def study_of(params: dict):
    """The one-condition study that reproduces a run's recorded identity parameters."""
    return config.validate({"env": params["env"], "reward": params["reward"], "algo": params["ddpg"],
                            **({"perception": {"affordances": params["affordances"]}} if "affordances" in params else {}),
                            "run": {**params["run"], "seeds": [params["seed"]]}, "conditions": [params["condition"]],
                            "results": {"compare_to": params["condition"]["name"]}}, "golden run parameters", recorded=True)


def train(case: str, work: Path, params: dict | None = None) -> tuple[Path, dict]:
    """Train one golden case from scratch in ``work`` (with recorded ``params``, or today's
    golden study); returns its run folder and its identity (parameters, behaviour versions)."""
    import torch

    if params is None:
        spec = {**case_study(case), "conditions": [CASES[case]], "results": {"compare_to": CASES[case]["name"]}}
        study = config.validate(json.loads(json.dumps(spec)), "uarl.golden.STUDY")
    else:
        study = study_of(params)
    torch.set_num_threads(1)
    il, cal = _inputs(work)
    P = SimpleNamespace(profile="golden", rl=work / "rl", require_clean=False, records=None)
    [spec] = rl.specs(study, P, il, cal)
    out = rl.run(spec, threads=1)
    c = study.conditions[0]
    return out, {"params": artifacts.canonical(pipeline.rl_run_params(study, c, spec.seed)),
                 "behaviour": spec.artifact.behaviour}


def read_logs(d: Path) -> dict[str, pd.DataFrame]:
    names = [*LOGS, *[n for n in OPTIONAL_LOGS if (d / n).exists()]]
    return {n: (pd.read_parquet(d / n) if n.endswith(".parquet") else pd.read_csv(d / n, keep_default_na=False))
            for n in names}


def write(kind: str | None = None, cases=None) -> Path:
    """(Re)write every golden case (or only ``cases``) of this machine's kind."""
    target = GOLDEN / (kind or machine_kind())
    staging = target.parent / f".{target.name}.partial"
    shutil.rmtree(staging, ignore_errors=True)
    with tempfile.TemporaryDirectory() as tmp:
        for case in tqdm(list(cases or CASES), desc="golden runs"):
            out, ident = train(case, Path(tmp) / case)
            (staging / case).mkdir(parents=True)
            for n in [*LOGS, *[n for n in OPTIONAL_LOGS if (out / n).exists()]]:
                shutil.copyfile(out / n, staging / case / n)
            artifacts.write_json(staging / case / "golden.json", {**ident, "case": case, "machine": artifacts.machine(),
                                                                  "machine_kind": machine_kind()})
    if cases and target.exists():  # the other cases of this kind stay as they are
        for other in target.iterdir():
            if other.is_dir() and not (staging / other.name).exists():
                shutil.copytree(other, staging / other.name)
    shutil.rmtree(target, ignore_errors=True)
    staging.rename(target)
    return target


def _first_difference(a: pd.DataFrame, b: pd.DataFrame) -> str | None:
    if list(a.columns) != list(b.columns):
        return f"columns {list(b.columns)} instead of {list(a.columns)}"
    if len(a) != len(b):
        n = min(len(a), len(b))
        head = _first_difference(a.iloc[:n].reset_index(drop=True), b.iloc[:n].reset_index(drop=True))
        return head or f"{len(b)} rows instead of {len(a)}"
    for c in a.columns:
        x, y = a[c].to_numpy(), b[c].to_numpy()
        same = (x == y) | (pd.isna(x) & pd.isna(y)) if x.dtype.kind == "f" or y.dtype.kind == "f" else (x == y)
        if not np.all(same):
            i = int(np.argmin(same))
            return f"column {c!r}, row {i}: {y[i]!r} instead of {x[i]!r}"
    return None


def _close_warmup(a: pd.DataFrame, b: pd.DataFrame, learning_starts: int, rtol: float = 1e-3) -> str | None:
    """The warm-up steps (random actions) agree within ``rtol`` (discrete columns exactly)."""
    a, b = a[a["step"] <= learning_starts].reset_index(drop=True), b[b["step"] <= learning_starts].reset_index(drop=True)
    if len(a) != len(b) or len(a) == 0:
        return f"{len(b)} warm-up rows instead of {len(a)}"
    for c in a.columns:
        x, y = a[c].to_numpy(), b[c].to_numpy()
        if x.dtype.kind == "f":
            ok = np.isclose(x, y, rtol=rtol, atol=1e-6, equal_nan=True)
        else:
            ok = x == y
        if not np.all(ok):
            i = int(np.argmin(ok))
            return f"warm-up column {c!r}, row {i}: {y[i]!r} instead of {x[i]!r} (rtol {rtol})"
    return None


def golden_kind(case: str, here: str | None = None) -> str:
    """The machine kind whose golden ``case`` a machine of kind ``here`` (this one's by default) replays: its
    own where it has one (compared bit for bit), else the first kind written (compared within a tolerance)."""
    here = here or machine_kind()
    kinds = sorted(p.name for p in GOLDEN.iterdir() if (p / case / "golden.json").exists()) if GOLDEN.exists() else []
    if not kinds:
        raise FileNotFoundError(f"no golden run {case!r} under {GOLDEN}: write them with python -m uarl.golden write")
    return here if here in kinds else kinds[0]


def replay(case: str, work: Path, kind: str | None = None) -> dict:
    """Re-train one golden case with its recorded parameters and compare it with the golden.

    Returns ``{"case", "exact", "difference", "declared", "components", "kind"}``: ``difference`` is
    None when the check passed (exact on the golden's machine kind; the warm-up within a
    tolerance on another kind), else where the logs first differ; ``declared`` lists the
    components whose version changed since the golden was written."""
    here = kind or machine_kind()
    gkind = golden_kind(case, here)
    if case in NATIVE_ONLY and gkind != here:
        return {"case": case, "exact": False, "difference": None, "declared": [], "kind": here, "golden_kind": gkind,
                "components": [], "skipped": f"not replayed: no golden of kind {here} (python -m uarl.golden write {case})"}
    gdir = GOLDEN / gkind / case
    meta = artifacts.read_json(gdir / "golden.json")
    out, ident = train(case, work, meta["params"])
    now = behaviour.versions(meta["behaviour"])
    declared = sorted(c for c in now if now[c] != meta["behaviour"][c])
    want, got = read_logs(gdir), read_logs(out)
    diffs = {n: (_first_difference(want[n], got[n]) if n in got else f"{n}: not written (the golden run has it)")
             for n in want}
    diffs.update({n: f"{n}: written (the golden run has none)" for n in got if n not in want})
    first = next(((n, d) for n, d in diffs.items() if d), None)
    exact = first is None
    if gkind == here:
        difference = None if exact else f"{first[0]}: {first[1]}"
    else:
        difference = _close_warmup(want["steps.parquet"], got["steps.parquet"], meta["params"]["ddpg"]["learning_starts"])
    return {"case": case, "exact": exact, "difference": difference, "declared": declared, "kind": here,
            "golden_kind": gkind, "components": sorted(meta["behaviour"])}


def verdict(results: list[dict]) -> list[str]:
    """One line per failed case: where it differs and which components to look at."""
    passed = set().union(*[set(r["components"]) for r in results if r["difference"] is None])
    lines = []
    for r in results:
        if r["difference"] is None:
            continue
        if r["declared"]:
            lines.append(f"golden run {r['case']!r} differs ({r['difference']}) after declared change(s) of {r['declared']}: "
                         "refresh the goldens with python -m uarl.golden write and commit them")
            continue
        suspects = sorted(set(r["components"]) - passed) or r["components"]
        lines.append(f"golden run {r['case']!r} ({r['golden_kind']}) differs from tests/golden: {r['difference']}. An undeclared "
                     f"behaviour change in {suspects}: bump the version of the one you changed in uarl/behaviour.py "
                     "(then python -m uarl.golden write)")
    return lines


def check(cases=None) -> list[dict]:
    with tempfile.TemporaryDirectory() as tmp:
        return [replay(c, Path(tmp) / c) for c in (cases or CASES)]


def main(argv: list[str]) -> int:
    cmd = argv[0] if argv else "check"
    if cmd == "write":
        print(f"wrote {write(cases=argv[1:] or None)}")
        return 0
    if cmd == "check":
        results = check(argv[1:] or None)
        for r in results:
            if r.get("skipped"):
                print(f"{r['case']}: {r['skipped']}")
                continue
            print(f"{r['case']}: {'bit for bit' if r['exact'] else 'NOT bit for bit'} against the {r['golden_kind']} golden "
                  f"on {r['kind']}" + ("" if r["difference"] is None else f"; FAILS: {r['difference']}"))
        lines = verdict(results)
        print("\n".join(lines) if lines else "every golden run replays")
        return 1 if lines else 0
    print("usage: python -m uarl.golden [write|check [case ...]]", file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
