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

Which records a study reads without a build is fixed by ``inputs.json`` beside the records: for
the study's *upstream key* (``pipeline.upstream_key``: the parameters and behaviour versions of
data, IL networks and calibration, the same on every machine) the identities of the inputs its
runs read. It is written when a run is exported; a records-only reader takes exactly the records
of those identities (records of other inputs, e.g. an experiment with another IL network, are
ignored and counted), never "the newest".
"""

from __future__ import annotations

import shutil
from pathlib import Path

from uarl import artifacts, behaviour, pipeline
from uarl.artifacts import MANIFEST, Artifact, ArtifactError

RECORD_FILES = (MANIFEST, "episodes.csv", "collisions.csv", "diagnostics.csv", "steps.parquet", "progress.json")
OPTIONAL_RECORD_FILES = ("evaluation.csv", "policy.pt")
"""Recorded where the run has them (``evaluation.csv``: runs with ``run.eval_episodes_per_map`` > 0; ``policy.pt``:
the final actor's weights, tens of KB, for runs whose actor is an MLP: deployment analyses need no re-training)."""


def record_files(manifest: dict) -> tuple[str, ...]:
    """What a run's record holds: ``RECORD_FILES`` and the optional logs its manifest lists."""
    return RECORD_FILES + tuple(f for f in OPTIONAL_RECORD_FILES if f in manifest.get("files", {}))
INPUTS = "inputs.json"


def inputs_path(root) -> Path:
    return Path(root).parent / INPUTS


def locked_inputs(study, root) -> dict | None:
    """The input identities the committed runs of ``study``'s upstream parameters read (None: none recorded)."""
    path = inputs_path(root)
    try:
        lock = artifacts.read_json(path)
    except FileNotFoundError:
        return None
    except ValueError as e:
        raise ArtifactError(f"{path}: corrupt ({e}): restore it from git") from None
    entry = lock.get(pipeline.upstream_key(study))
    return None if entry is None else dict(entry["inputs"])


def lock_inputs(study, root, inputs: dict) -> None:
    """Record (once) which input identities the runs of ``study``'s upstream parameters read. The
    first recorded identity of an input stays (another machine kind may rebuild other weights
    from the same parameters: its runs are other records, not this study's)."""
    if not inputs:
        return
    path = inputs_path(root)
    try:
        lock = artifacts.read_json(path)
    except FileNotFoundError:
        lock = {}
    key = pipeline.upstream_key(study)
    entry = lock.setdefault(key, {"inputs": {}, "upstream": {"seed": study.seed, "data": study.data.model_dump(mode="json"),
                                                             "il": pipeline.imitation_params(study),
                                                             "calibration": pipeline.calibration_params(study)}})
    new = {k: v for k, v in inputs.items() if k not in entry["inputs"]}
    if new:
        entry["inputs"].update(new)
        artifacts.write_json(path, lock)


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
    for name in record_files(man)[1:]:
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
    """The run's valid record if it has one, else its artifact folder if valid, else None. The record
    first: a run retrained here only for its final model (a sitting without the build folder, on another
    CPU kind whose simulator differs in the last digits) keeps the committed logs as the study's, so every
    machine's analysis reads the same logs as a fresh clone's ``make figures``."""
    if is_recorded(spec):
        return record_dir(spec)
    return spec.artifact.dir if spec.artifact.is_valid() else None


def export(spec) -> Path:
    """Copy a finished run's manifest and logs into its record folder (atomically: all or nothing)."""
    d = record_dir(spec)
    if d is None:
        raise ValueError(f"{spec.name}: no record folder configured for profile {spec.artifact.profile!r}")
    man = spec.artifact.manifest()  # complete and uncorrupted, or an error naming the folder
    if is_recorded(spec):
        return d
    staging = d.parent / f".{d.name}.partial"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    for name in record_files(man):
        shutil.copyfile(spec.artifact.path(name), staging / name)
    verify(staging, spec.artifact.key)
    if d.exists():  # same name, not valid (checked above): replaced
        shutil.rmtree(d)
    staging.rename(d)
    lock_inputs(spec.study, d.parent, spec.artifact.inputs)
    return d


def require_built(runs) -> None:
    """Every run's full artifact (with its final model) is here; a record alone is not enough."""
    missing = [r.name for r in runs if not r.artifact.is_valid()]
    if missing:
        raise ArtifactError(f"runs {missing} have no complete artifact under {runs[0].artifact.root} (their final models are "
                            "needed here; a committed record holds only logs): run notebooks/05_train with the same parameters")


def plan(runs, need_models=()) -> list:
    """The runs to train: those with neither a complete artifact nor a valid record, and those
    in ``need_models`` (a later notebook drives their final model) without a complete artifact."""
    needed = {r.artifact.dir.name for r in need_models}
    todo = [(is_recorded(r), r) for r in runs if not r.artifact.is_valid()]
    todo = [(rec, r) for rec, r in todo if not rec or r.artifact.dir.name in needed]
    # runs the study has no record of first, then those retrained only for their final model (a sitting
    # without the build folder: the study's answer needs the records, a later notebook the models); within
    # each, the primary comparison and the positive control first (the pre-registration's order), then the
    # rest, seed-major: a part of the study that finishes is paired across conditions
    return [r for rec, r in sorted(todo, key=lambda t: (t[0], t[1].condition.name not in first_conditions(t[1].study), t[1].seed))]


def kind_of(manifest: dict) -> str:
    """The machine kind a record ran on (``artifacts.machine_kind``; records from before kinds were recorded: from
    their CPU's name alone, without its vector units)."""
    m = manifest.get("machine") or {}
    return m.get("kind") or artifacts.machine_kind(m.get("cpu", ""), set())


def seed_kinds(runs) -> dict[int, set[str]]:
    """Per seed, the machine kinds its recorded (or built) arms ran on."""
    out: dict[int, set[str]] = {}
    for r in runs:
        man = None
        if r.artifact.is_valid():
            man = r.artifact.manifest()
        elif (d := record_dir(r)) is not None and (d / MANIFEST).exists():
            man = artifacts.read_json(d / MANIFEST)
        if man is not None:
            out.setdefault(int(r.seed), set()).add(kind_of(man))
    return out


def for_this_kind(todo, runs, here: str | None = None, say=print) -> list:
    """``todo`` without the runs whose seed has arms on another machine kind than this one (``run.one_kind_per_seed``):
    those are left, named, to a machine of their seed's kind. A seed whose arms already span kinds is named too:
    the protocol's rule re-trains it on one kind."""
    if not todo or not todo[0].study.run.one_kind_per_seed:
        return list(todo)
    here = here or artifacts.machine_kind()
    kinds = seed_kinds(runs)
    keep, away = [], {}
    for r in todo:
        k = kinds.get(int(r.seed), set())
        if k and k != {here}:
            away.setdefault(int(r.seed), k)
        else:
            keep.append(r)
    for seed, k in sorted(away.items()):
        say(f"seed {seed}: its recorded arms ran on {sorted(k)}, this machine is {here}: its runs are left to a "
            f"{'/'.join(sorted(k))} machine" + (" (its arms span kinds: re-train it on one)" if len(k) > 1 else ""))
    return keep


def first_conditions(study) -> set[str]:
    """The conditions trained first: the primary treatment, its controls and the positive controls."""
    res = study.results
    return ({res.primary_treatment} if res.primary_treatment else set()) | set(res.primary_controls) \
        | {c.name for c in study.conditions if c.role == "positive_control"}


class _Recorded:
    """An input artifact known only by the content hash a record's manifest names."""

    def __init__(self, content_hash: str) -> None:
        self.content_hash = content_hash


def recorded_specs(study, P, say=print, partial: bool = False) -> list:
    """Every (condition, seed) run of ``study`` from its committed record alone (no build folder).

    The inputs are those ``inputs.json`` names for the study's upstream key; each run's key is
    computed from *this* study's parameters, the declared behaviour versions and those inputs,
    and its record must be there under that key with every file as its manifest lists it.
    Records of the same runs with other inputs are ignored (``say`` reports how many). A run
    without a valid record is an error that names it; with ``partial`` (a study in progress) a run
    with no record folder at all is left out, and one whose folder does not verify is still an error."""
    root = Path(P.records)
    named = locked_inputs(study, root)
    if named is None and any(pipeline.input_names(c, study.algo.encoder) for c in study.conditions):
        if partial:
            return []
        raise ArtifactError(f"{inputs_path(root)} names no inputs for this study's data, IL and calibration parameters "
                            f"(upstream key {pipeline.upstream_key(study)}): its runs were never recorded; build them "
                            "(make paper), or use the parameters the records were made with")
    out, missing, ignored = [], [], 0
    for c in study.conditions:
        needs = pipeline.input_names(c, study.algo.encoder)
        for seed in study.seeds_of(c):
            try:
                inputs = {k: _Recorded(named[k]) for k in needs}
            except (KeyError, TypeError):
                if not partial:
                    missing.append(f"{c.name}_seed{seed}")
                continue
            art = pipeline.rl_run(study, P, c, seed, inputs)
            if partial and not (root / art.dir.name).exists():
                pass  # not recorded yet
            elif partial:
                verify(root / art.dir.name, art.key)  # there but not whole: an error naming it
                out.append(pipeline.RunSpec(study, c, int(seed), art, {}, root))
            elif is_valid_record(root / art.dir.name, art.key):
                out.append(pipeline.RunSpec(study, c, int(seed), art, {}, root))
            else:
                missing.append(f"{c.name}_seed{seed}")
            ignored += sum(1 for m in root.glob(f"{c.name}_seed{seed}-*") if m.name != art.dir.name)
    if missing:
        raise ArtifactError(f"no committed record under {root} for runs {missing[:6]}{' ...' if len(missing) > 6 else ''} "
                            f"({len(missing)} of {len(study.conditions) * len(study.run.seeds)}) with this study's parameters, "
                            f"behaviour versions and the inputs {inputs_path(root).name} names: train them (make paper) or "
                            "name fewer seeds/conditions")
    if ignored:
        say(f"records: ignored {ignored} record(s) of the same runs with other parameters or inputs under {root}")
    return out


def is_valid_record(directory: Path, key: str) -> bool:
    try:
        verify(directory, key)
        return True
    except ArtifactError:
        return False


# --------------------------------------------------------------------------------------
# Committed upstream artifacts: the IL networks and the calibration the runs read
# --------------------------------------------------------------------------------------
UPSTREAM = "upstream"
UPSTREAM_KINDS = {"imitation": "imitation_params", "risk_calibration": "calibration_params"}


def upstream_root(root) -> Path:
    return Path(root).parent / UPSTREAM


def publish_upstream(study, root, *arts) -> list[Path]:
    """Commit-ready copies of the runs' upstream artifacts (the IL networks, the calibration) beside
    the records (``<records>/../upstream/<name>-<key>/``, every file with its hash in the manifest),
    indexed by the study's upstream key: another machine, whose simulator rebuilds other data and
    weights from the same parameters, then reads these and reuses the records."""
    up = upstream_root(root)
    index_path = up / "index.json"
    try:
        index = artifacts.read_json(index_path)
    except FileNotFoundError:
        index = {}
    entry = index.setdefault(pipeline.upstream_key(study), {})
    out = []
    for a in arts:
        if a.kind not in UPSTREAM_KINDS:
            raise ValueError(f"{a.kind}: not an upstream artifact kind; allowed: {sorted(UPSTREAM_KINDS)}")
        target = _copy_artifact(a, up)
        entry.setdefault(a.kind, a.dir.name)
        out.append(target)
    artifacts.write_json(index_path, index)
    return out


def _upstream_holding(study, root, kind: str):
    """(upstream folder, artifact name) of the committed ``kind`` for this study's upstream key: beside
    ``root``'s records first, else beside another profile's (``results/*/upstream``: the key names every
    parameter and behaviour version that determines the artifact, so a profile that shares the key, such
    as paper_sac with paper, reads the same networks instead of rebuilding other weights), else None."""
    key = pipeline.upstream_key(study)
    own = upstream_root(root)
    for up in [own, *sorted(p for p in Path(root).parent.parent.glob(f"*/{UPSTREAM}") if p != own)]:
        try:
            name = artifacts.read_json(up / "index.json").get(key, {}).get(kind)
        except FileNotFoundError:
            continue
        if name is not None:
            return up, name
    return None


def committed_upstream(study, root, kind: str):
    """The committed upstream artifact of ``kind`` for this study's upstream key (``_upstream_holding``),
    verified (same parameters and behaviour versions as this study's, every file as its manifest lists),
    or None."""
    found = _upstream_holding(study, root, kind)
    if found is None:
        return None
    up, name = found
    man_path = up / name / MANIFEST
    try:
        man = artifacts.read_json(man_path)
    except (FileNotFoundError, ValueError) as e:
        raise ArtifactError(f"{man_path}: missing or corrupt ({e}): restore {up / name} from git") from None
    params = getattr(pipeline, UPSTREAM_KINDS[kind])(study)
    if artifacts.canonical(params) != man["params"] or man.get("behaviour") != behaviour.versions(man.get("behaviour", {})):
        return None  # made by other parameters or another behaviour version: not this study's
    art = Artifact(root=up, name=man["name"], kind=kind, params=params, inputs=man["inputs"], behaviour=man["behaviour"],
                   seed=man.get("seed"), profile=man.get("profile", ""))
    art.manifest()  # same key, every file as listed: else an error naming the file
    return art


def perception_root() -> Path:
    """Where perception networks are committed (``results/perception/<name>-<key>/``): every study and
    tuning round whose parameters name the same network reads that copy, on any machine."""
    from uarl.paths import ROOT

    return ROOT / "results" / "perception"


def committed_perception(art):
    """The committed copy of the perception artifact ``art`` (same key: the key names its parameters and
    behaviour versions only), verified; None if there is none."""
    target = perception_root() / art.dir.name
    if not (target / MANIFEST).exists():
        return None
    copy = Artifact(root=perception_root(), name=art.name, kind=art.kind, params=art.params, inputs=art.inputs,
                    behaviour=art.behaviour, seed=art.seed, profile=art.profile)
    copy.manifest()  # every file as listed: else an error naming the file
    return copy


def publish_perception(art) -> Path:
    """A verified perception artifact copied (all or nothing) to ``perception_root()``."""
    perception_root().mkdir(parents=True, exist_ok=True)
    return _copy_artifact(art, perception_root())


def reference_root(P) -> Path:
    """Where a publishing profile commits its competence reference (``results/<profile>/competence/``)."""
    return Path(P.records).parent / "competence"


def competence_reference(study, P, il=None):
    """The competence reference artifact (the expert's, the IL policy's and the random policy's episodes):
    with ``il`` built here, the build's (committed beside the records by ``publish_reference``), or that
    committed copy where the build has none; without
    (a fresh clone's ``make figures``), its committed copy, found by the IL identity ``inputs.json`` names.
    Raises ``ArtifactError`` naming what is missing."""
    if il is not None:
        built = pipeline.competence_reference(study, P, il)
        if not built.is_valid() and getattr(P, "publish", False):  # its committed copy, verified, spares the episodes
            committed = pipeline.competence_reference(study, P, il, root=reference_root(P))
            if committed.is_valid():
                return committed
        return built
    named = locked_inputs(study, P.records) if getattr(P, "records", None) is not None else None
    if not named or "imitation" not in named:
        raise ArtifactError(f"no IL networks built here and {inputs_path(P.records) if getattr(P, 'records', None) else 'no records folder'} "
                            "names none for this study: build them (make paper) to evaluate the reference policies")
    ref = pipeline.competence_reference(study, P, _Recorded(named["imitation"]), root=reference_root(P))
    if not ref.is_valid():
        raise ArtifactError(f"{ref.dir}: the committed competence reference of these parameters and IL networks is not there "
                            "(or not whole): run notebooks/08_competence where the IL networks are built")
    return ref


def publish_reference(ref, P) -> Path:
    """Commit-ready copy of a built competence reference (every file its manifest lists, atomically)."""
    return _copy_artifact(ref, reference_root(P))


def _copy_artifact(a, root: Path) -> Path:
    """A verified artifact copied (once, atomically: all or nothing) to ``root/<its folder name>``."""
    a.manifest()  # complete and verified
    target = root / a.dir.name
    if not target.exists():
        staging = root / f".{a.dir.name}.partial"
        shutil.rmtree(staging, ignore_errors=True)
        shutil.copytree(a.dir, staging, ignore=shutil.ignore_patterns(".*"))
        staging.rename(target)
    return target


def some_recorded_specs(study, P) -> list:
    """The runs of ``study`` that have a committed record, from the records alone; unlike
    ``recorded_specs``, runs not recorded yet (a study in progress) are left out, not an error;
    a record that is there but does not verify still is one."""
    return recorded_specs(study, P, say=lambda *_: None, partial=True)
