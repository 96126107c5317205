"""Artifacts: atomic writes, identities, manifests written last.

Every file is written to a temporary name in its destination folder and renamed into
place. An *artifact* (a dataset, the IL networks, a table, one RL run) is a folder
``<root>/<name>-<key>/`` whose ``key`` hashes everything that determines its content:
its kind, its effective parameters, the identities of the artifacts it reads and the
declared behaviour version of every component that makes it (``uarl.behaviour``; never
the bytes of source files, so docstrings, comments and refactors keep every key). It is built in a staging
folder under an exclusive lock; its ``manifest.json`` (parameters, inputs, seed, package
versions, git commit, and the SHA-256 of every file) is written last, and only then is
the folder renamed to its final name. So an artifact that exists under its final name is
complete; it is reused only if its manifest records the same key and every file still
has its recorded hash; nothing of another identity is ever touched.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass, field
from datetime import datetime, timezone
from functools import cached_property
from importlib import metadata
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pandas as pd

from uarl.paths import ROOT

PACKAGES = ("torch", "gymnasium", "highway-env", "stable-baselines3", "numpy", "pandas", "pygame-ce", "matplotlib",
            "pydantic", "scikit-learn")
MANIFEST = "manifest.json"
OUTPUT_DIRS = ("figures", "results")
"""Tracked folders the study writes into: changes there do not make the work tree dirty."""


class ArtifactError(RuntimeError):
    """A missing, partial, corrupt or locked artifact (the message names the folder or file)."""


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600 files; artifacts are for everyone to read
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_json(path: str | os.PathLike, obj: Any) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n")


def read_json(path: str | os.PathLike) -> Any:
    return json.loads(Path(path).read_text())


def _jsonable(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    if hasattr(o, "__dataclass_fields__"):
        from dataclasses import asdict

        return asdict(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def save_npz(path: str | os.PathLike, **arrays: np.ndarray) -> None:
    """A compressed ``.npz`` that is byte-for-byte reproducible.

    ``np.savez_compressed`` stamps each member with the current time; here every member
    gets a fixed timestamp, so the same arrays always give the same bytes.
    """
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=6) as zf:
            for name in sorted(arrays):
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.asanyarray(arrays[name]), allow_pickle=False)
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, buf.getvalue(), compresslevel=6)


def git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", *(f":!{d}" for d in OUTPUT_DIRS)],
            cwd=ROOT, capture_output=True, text=True, timeout=10,
        ).stdout.strip()
        return out + ("-dirty" if dirty else "")
    except Exception:  # not a git checkout
        return "unknown"


def dirty_files() -> list[str]:
    """Tracked files (outside the study's output folders) that differ from the commit."""
    try:
        out = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", *(f":!{d}" for d in OUTPUT_DIRS)],
            cwd=ROOT, capture_output=True, text=True, timeout=10, check=True,
        ).stdout
    except Exception:  # not a git checkout: nothing can be attributed to a commit
        return ["<not a git checkout>"]
    return [line[3:] for line in out.splitlines() if line.strip()]


def _listed(files: list[str], n: int = 5) -> str:
    return ", ".join(files[:n]) + (" ..." if len(files) > n else "")


def require_clean_tree(profile: str) -> None:
    """The paper profile writes only from a committed work tree (its manifests name a real commit)."""
    dirty = dirty_files()
    if dirty:
        raise ArtifactError(f"profile {profile!r} refuses to write from a dirty work tree ({_listed(dirty)}): commit or "
                            "stash the change, or use another profile (e.g. smoke)")


def require_committed(what: str) -> str:
    """``what`` (a folder of committed results) is written from a committed work tree only: returns the commit that
    writes it, the one its manifest names (``manifest(..., git_commit=...)``: a file edited while the work runs does
    not make the record name a dirty tree; the code that ran is this commit's)."""
    dirty = dirty_files()
    if dirty:
        raise ArtifactError(f"{what} is written from a committed work tree only; uncommitted: {_listed(dirty)}")
    return git_commit()


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def machine_kind(cpu: str | None = None, flags: set[str] | None = None) -> str:
    """The kind of CPU whose kernels a run's floats depend on: vendor and the widest vector units it has
    (``intel-amx``, ``intel-avx512``, ``amd-avx512bf16``, ``amd-avx512``, ``amd-avx2``, ...). Two machines of one
    kind compute the same floats; of two kinds they differ in the 6th digit."""
    if cpu is None or flags is None:
        cpu, flags = "", set()
        with contextlib.suppress(OSError):
            for line in Path("/proc/cpuinfo").read_text().splitlines():
                if line.startswith("model name") and not cpu:
                    cpu = line.split(":", 1)[1].strip()
                if line.startswith("flags") and not flags:
                    flags = set(line.split(":", 1)[1].split())
    vendor = "intel" if "intel" in cpu.lower() else "amd" if "amd" in cpu.lower() else (platform.machine() or "cpu")
    for flag, name in (("amx_bf16", "amx"), ("avx512_bf16", "avx512bf16"), ("avx512f", "avx512"), ("avx2", "avx2")):
        if flag in flags:
            return f"{vendor}-{name}"
    return vendor


def machine() -> dict[str, Any]:
    """Where an artifact was made: CPU model, cores, architecture, and the GPU if torch sees one
    (informational: never part of an identity)."""
    cpu = platform.processor() or ""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    out: dict[str, Any] = {"cpu": cpu, "cores": os.cpu_count(), "arch": platform.machine(), "kind": machine_kind()}
    torch = sys.modules.get("torch")  # only if already imported: a manifest never pulls torch in
    if torch is not None and torch.cuda.is_available():
        out["gpu"] = torch.cuda.get_device_name(0)
    return out


def manifest(kind: str, params: dict, seed: int | None, **extra: Any) -> dict:
    """The manifest of one artifact: what made it, from what, with which code, on which machine."""
    return {
        "kind": kind,
        "params": params,
        "seed": seed,
        "packages": package_versions(),
        "machine": machine(),
        "git_commit": git_commit(),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        **extra,
    }


def canonical(obj: Any) -> Any:
    """``obj`` as it reads back from JSON (tuples become lists, numpy scalars numbers)."""
    return json.loads(json.dumps(obj, sort_keys=True, default=_jsonable))


def digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(canonical(obj), sort_keys=True).encode()).hexdigest()


def sha256_file(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def identity_key(kind: str, params: dict, inputs: dict, behaviour: dict[str, int]) -> str:
    """An artifact's key: its kind, effective parameters, inputs' identities and components' versions."""
    return digest({"kind": kind, "params": params, "inputs": inputs, "behaviour": behaviour})[:12]


_VERIFIED: dict[str, tuple] = {}
"""Folder -> (name, size, mtime) of its manifest and files when their hashes were last verified."""


@dataclass(frozen=True)
class Artifact:
    """One artifact: where it lives, what makes it, and whether what is there is it."""

    root: Path
    name: str
    """Readable part of the folder name."""
    kind: str
    params: dict
    """The effective parameters that determine the content."""
    inputs: dict = field(default_factory=dict)
    """Name -> identity (content hash) of every artifact read."""
    behaviour: dict = field(default_factory=dict)
    """Declared version of every behaviour component that determines the content (``uarl.behaviour.versions``)."""
    seed: int | None = None
    profile: str = ""
    require_clean: bool = False
    """Refuse to build from a dirty work tree (the paper profile)."""
    made_by: str = ""
    """The notebook that makes it (named in the error when it is missing)."""

    @cached_property
    def key(self) -> str:
        return identity_key(self.kind, self.params, self.inputs, self.behaviour)

    @property
    def dir(self) -> Path:
        return Path(self.root) / f"{self.name}-{self.key}"

    @property
    def staging(self) -> Path:
        return Path(self.root) / f".{self.name}-{self.key}.partial"

    def path(self, filename: str) -> Path:
        return self.dir / filename

    def manifest(self) -> dict:
        """The verified manifest: same key, every file present with its recorded hash."""
        path = self.dir / MANIFEST
        if not path.exists():
            raise ArtifactError(f"no {self.kind} artifact at {self.dir} (no {MANIFEST}): it has not been made with these "
                                f"parameters and inputs yet; run {self.made_by or 'the notebook that makes it'} first")
        try:
            man = read_json(path)
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise ArtifactError(f"{path}: corrupt manifest ({e})") from None
        if man.get("key") != self.key:
            raise ArtifactError(f"{path}: records key {man.get('key')!r}, expected {self.key!r}")
        files = man.get("files", {})
        missing = [self.dir / f for f in files if not (self.dir / f).exists()]
        if missing:
            raise ArtifactError(f"{missing[0]}: missing (listed in {path})")
        stamp = tuple((f, st.st_size, st.st_mtime_ns) for f in [MANIFEST, *sorted(files)] for st in [(self.dir / f).stat()])
        if _VERIFIED.get(str(self.dir)) == stamp:  # hashed before and untouched since: not hashed again
            return man
        for fname, h in files.items():
            f = self.dir / fname
            if sha256_file(f) != h:
                raise ArtifactError(f"{f}: content differs from its manifest (corrupt or changed): delete {self.dir} to rebuild")
        _VERIFIED[str(self.dir)] = stamp
        return man

    def is_valid(self) -> bool:
        try:
            self.manifest()
            return True
        except ArtifactError:
            return False

    @property
    def content_hash(self) -> str:
        """What a reader records as its input: the hash of this artifact's file hashes."""
        return self.manifest()["content_hash"]

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Exclusive: a second writer of the same artifact fails at once, naming the first."""
        Path(self.root).mkdir(parents=True, exist_ok=True)
        lock_path = Path(self.root) / f".{self.name}-{self.key}.lock"
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
                raise ArtifactError(f"{self.dir} is being written by another process (pid {holder}); "
                                    "wait for it to finish or stop it") from None
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
            yield
        finally:
            os.close(fd)

    @contextlib.contextmanager
    def build(self, resume: bool = False, exclude: tuple[str, ...] = (), facts: dict | None = None, **extra: Any) -> Iterator[Path]:
        """Yield the staging folder; on success write the manifest last and move it into place.

        ``resume`` keeps a staging folder of the same identity left by an interrupted
        build (resumable RL runs); otherwise it starts empty. Files under ``exclude``
        (e.g. checkpoints) are deleted before the manifest is written. ``facts`` (a dict
        the caller fills while building) and ``extra`` go into the manifest.
        """
        if self.require_clean:
            require_clean_tree(self.profile)
        with self.lock():
            staging = self.staging
            if staging.exists() and not resume:
                shutil.rmtree(staging)
            staging.mkdir(parents=True, exist_ok=True)
            yield staging
            for name in exclude:
                target = staging / name
                if target.is_dir():
                    shutil.rmtree(target)
                elif target.exists():
                    target.unlink()
            files = {str(p.relative_to(staging)): sha256_file(p) for p in sorted(staging.rglob("*"))
                     if p.is_file() and p.name != MANIFEST and not p.name.startswith(".")}
            man = manifest(self.kind, canonical(self.params), self.seed, key=self.key, name=self.name, profile=self.profile,
                           inputs=self.inputs, behaviour=self.behaviour,
                           files=files, content_hash=digest(files), **extra, **(facts or {}))
            if self.require_clean:  # edited while building: the manifest would name no real commit
                require_clean_tree(self.profile)
            write_json(staging / MANIFEST, man)
            if self.dir.exists():  # same identity, but invalid (we hold the lock): replaced
                shutil.rmtree(self.dir)
            os.replace(staging, self.dir)

    def ensure(self, make, reuse: bool = True, **extra: Any) -> dict:
        """Reuse the artifact if valid, else ``make(staging_dir)`` it. Returns the manifest."""
        if reuse and self.is_valid():
            return self.manifest()
        with self.build(**extra) as d:
            make(d)
        return self.manifest()


def markdown_table(df, floatfmt: str = ".4g") -> str:
    """A GitHub-flavoured Markdown table of a DataFrame (a named index becomes columns)."""
    def fmt(v):
        if isinstance(v, (float, np.floating)):
            return "" if pd.isna(v) else format(float(v), floatfmt)
        return str(v)

    show_index = not any(n is not None for n in df.index.names)
    if not show_index:
        df = df.reset_index()
    cols = ([""] if show_index else []) + [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for idx, row in df.iterrows():
        cells = ([fmt(idx)] if show_index else []) + [fmt(v) for v in row.tolist()]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


CSV_FLOAT = "%.8g"
"""Tables' precision: 8 significant digits, so that the order of a floating-point sum (which moves
the 15th digit between machines and library versions) never changes a table's bytes."""


def write_figure(fig, path: str | os.PathLike, dpi: int = 110, tight: bool = True, close: bool = True,
                 stamp_free: bool = False) -> Path:
    """The one writer of a figure file: ``path``'s format from its suffix, written atomically (a killed write leaves
    no half file), after ``tight_layout`` (``tight``: the layout; else the bounding box is cropped to the drawing);
    ``stamp_free``: no software or date stamp in the file, so that the same figure gives the same bytes on any
    matplotlib version. The figure closed after (``close``)."""
    path = Path(path)
    fmt = path.suffix.lstrip(".")
    kw = {"metadata": {"CreationDate": None} if fmt == "pdf" else {"Software": None}} if stamp_free else {}
    if tight:
        fig.tight_layout()
    else:
        kw["bbox_inches"] = "tight"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi, **kw)
    if close:
        import matplotlib.pyplot as plt

        plt.close(fig)
    return path


def write_table(df, directory: str | os.PathLike, name: str, floatfmt: str = ".4g") -> list[Path]:
    """``name.csv`` (``CSV_FLOAT``) and ``name.md`` atomically."""
    directory = Path(directory)
    with atomic_path(directory / f"{name}.csv") as tmp:
        df.to_csv(tmp, float_format=CSV_FLOAT)
    with atomic_path(directory / f"{name}.md") as tmp:
        tmp.write_text(markdown_table(df, floatfmt))
    return [directory / f"{name}.csv", directory / f"{name}.md"]
