"""Committed records of finished DDPG runs: results are data.

A run's artifact folder (``build/<profile>/rl/<name>-<key>/``) holds its model, recordings and
logs. Its *record* (``results/<profile>/runs/<name>-<key>/`` for the paper profile) holds only
what later analysis reads and git can carry: the manifest and the logs (``RECORD_FILES``),
never checkpoints, models, replay buffers or camera frames. A record is valid for a run
exactly when its manifest records the run's key and every recorded file has the hash the
manifest lists for it, so a committed record stands in for a run of the same identity
(same parameters, same inputs' content, same code) and for nothing else.

``make paper`` trains only the runs without a valid record (and those whose model a later
notebook needs); ``make figures`` reads only records.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from uarl import artifacts
from uarl.artifacts import MANIFEST, ArtifactError

RECORD_FILES = (MANIFEST, "episodes.csv", "collisions.csv", "diagnostics.csv", "steps.parquet", "progress.json")


def record_dir(spec) -> Path | None:
    return None if spec.record_root is None else Path(spec.record_root) / spec.artifact.dir.name


def verify(directory: Path, key: str) -> dict:
    """The record's manifest if it is the run ``key`` and every recorded file matches it."""
    path = Path(directory) / MANIFEST
    if not path.exists():
        raise ArtifactError(f"no record at {directory} (no {MANIFEST})")
    try:
        man = artifacts.read_json(path)
    except ValueError as e:
        raise ArtifactError(f"{path}: corrupt manifest ({e})") from None
    if man.get("key") != key:
        raise ArtifactError(f"{path}: records key {man.get('key')!r}, expected {key!r}")
    files = man.get("files", {})
    for name in RECORD_FILES[1:]:
        f = Path(directory) / name
        if name not in files:
            raise ArtifactError(f"{path}: lists no {name} (a run of another version of the code?)")
        if not f.exists():
            raise ArtifactError(f"{f}: missing (listed in {path})")
        if artifacts.sha256_file(f) != files[name]:
            raise ArtifactError(f"{f}: content differs from its manifest (corrupt or changed): delete {directory}")
    return man


def is_recorded(spec) -> bool:
    d = record_dir(spec)
    if d is None:
        return False
    try:
        verify(d, spec.artifact.key)
        return True
    except ArtifactError:
        return False


def source(spec) -> Path | None:
    """The run's artifact folder if valid, else its valid record, else None."""
    if spec.artifact.is_valid():
        return spec.artifact.dir
    return record_dir(spec) if is_recorded(spec) else None


def export(spec) -> Path:
    """Copy a finished run's manifest and logs into its record folder (atomically: all or nothing)."""
    d = record_dir(spec)
    if d is None:
        raise ValueError(f"{spec.name}: no record folder configured for profile {spec.artifact.profile!r}")
    spec.artifact.manifest()  # complete and uncorrupted, or an error naming the folder
    if is_recorded(spec):
        return d
    staging = d.parent / f".{d.name}.partial"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    for name in RECORD_FILES:
        shutil.copyfile(spec.artifact.path(name), staging / name)
    verify(staging, spec.artifact.key)
    if d.exists():  # same name, not valid (checked above): replaced
        shutil.rmtree(d)
    staging.rename(d)
    return d


def require_built(runs) -> None:
    """Every run's full artifact (with its final model) is here; a record alone is not enough."""
    missing = [r.name for r in runs if not r.artifact.is_valid()]
    if missing:
        raise ArtifactError(f"runs {missing} have no complete artifact under {runs[0].artifact.root} (their final models are "
                            "needed here; a committed record holds only logs): run notebooks/05_ddpg with the same parameters")


def plan(runs, need_models=()) -> list:
    """The runs to train: those with neither a complete artifact nor a valid record, and those
    in ``need_models`` (a later notebook drives their final model) without a complete artifact."""
    needed = {r.artifact.dir.name for r in need_models}
    todo = [r for r in runs if not r.artifact.is_valid() and (r.artifact.dir.name in needed or not is_recorded(r))]
    return sorted(todo, key=lambda r: r.seed)  # seed-major: a part of the study that finishes is paired across conditions


def train_and_record(todo, runs, *, poll_s: float = 20.0, **run_all_kwargs) -> None:
    """Train ``todo`` (``rl.run_all``) and export every run of ``runs`` to its record as soon as
    it is complete (a watcher thread, every ``poll_s`` seconds, and once at the end), so that a
    study cut short (a session that ends, a machine taken back) keeps every run that finished."""
    import threading

    from uarl import rl

    done: set[str] = set()  # exported in this call: not hashed again at every poll

    def export_finished() -> None:
        for r in runs:
            name = r.artifact.dir.name
            if name not in done and r.record_root is not None and r.artifact.is_valid():
                export(r)
                done.add(name)

    stop = threading.Event()

    def watch() -> None:
        while not stop.wait(poll_s):
            try:
                export_finished()
            except Exception:  # noqa: BLE001 - a failed copy is retried at the next poll and at the end
                pass

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        if todo:
            rl.run_all(todo, **run_all_kwargs)
    finally:
        stop.set()
        watcher.join()
        export_finished()


class _Recorded:
    """An input artifact known only by the content hash a record's manifest names."""

    def __init__(self, content_hash: str) -> None:
        self.content_hash = content_hash


def recorded_specs(study, P) -> list:
    """Every (condition, seed) run of ``study`` from its committed record alone (no build folder).

    A record is taken for a run when the key computed from *this* study's parameters, *this*
    code and the inputs the record names equals the record's key: the record was made by these
    parameters and this code. All runs must share one set of inputs (one IL network, one
    calibration): the inputs the newest records name. A run without a valid record of those
    inputs is an error that names it (never a silent fall back to records of other inputs)."""
    from uarl import pipeline, rl

    root = Path(P.records)
    cells = [(c, int(seed)) for c in study.conditions for seed in study.run.seeds]
    candidates: dict = {}  # (condition name, seed) -> [(artifact, named inputs, created)]
    for c, seed in cells:
        for m in sorted(root.glob(f"{c.name}_seed{seed}-*/{MANIFEST}")):
            try:
                man = artifacts.read_json(m)
            except ValueError:
                continue
            named = man.get("inputs", {})
            art = pipeline.rl_run(study, P, c, seed, {k: _Recorded(v) for k, v in named.items()})
            if art.key == man.get("key") and is_valid_record(m.parent, art.key):
                candidates.setdefault((c.name, seed), []).append((art, named, man.get("created", "")))
    newest: dict = {}  # input name -> (created, identity) of the newest record naming it
    for cands in candidates.values():
        for _, named, created in cands:
            for k, v in named.items():
                if k not in newest or created > newest[k][0]:
                    newest[k] = (created, v)
    assignment = {k: v for k, (_, v) in newest.items()}
    pick, missing = {}, []
    for c, seed in cells:
        ok = [x for x in candidates.get((c.name, seed), []) if all(assignment[k] == v for k, v in x[1].items())]
        if ok:
            pick[(c.name, seed)] = max(ok, key=lambda x: x[2])
        else:
            missing.append(f"{c.name}_seed{seed}")
    if missing:
        raise ArtifactError(f"no committed record under {root} for runs {missing[:6]}{' ...' if len(missing) > 6 else ''} "
                            f"({len(missing)} of {len(cells)}) with this study's parameters and code and the inputs of the "
                            "newest records: train them (make paper) or name fewer seeds/conditions")
    return [rl.RunSpec(study, c, seed, pick[(c.name, seed)][0], {}, root) for c, seed in cells]


def is_valid_record(directory: Path, key: str) -> bool:
    try:
        verify(directory, key)
        return True
    except ArtifactError:
        return False
