"""Atomic artifact writing and manifests.

Every artifact is written to a temporary file in its destination folder and renamed into
place, so an interrupted run never leaves a half-written file under the final name. Each
artifact family has a JSON manifest with its parameters, seed, package versions and the
git commit of the code that made it.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import platform
import subprocess
import tempfile
import zipfile
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from uarl.paths import ROOT

PACKAGES = ("torch", "gymnasium", "highway-env", "stable-baselines3", "numpy", "pandas", "pygame-ce", "matplotlib")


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
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT, capture_output=True, text=True, timeout=10
        ).stdout.strip()
        return out + ("-dirty" if dirty else "")
    except Exception:  # not a git checkout
        return "unknown"


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def manifest(kind: str, params: dict, seed: int | None, **extra: Any) -> dict:
    """The manifest of one artifact: what made it, from what, with which code."""
    return {
        "kind": kind,
        "params": params,
        "seed": seed,
        "packages": package_versions(),
        "git_commit": git_commit(),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        **extra,
    }


def same_params(manifest_path: str | os.PathLike, params: dict) -> bool:
    """Does the manifest at ``manifest_path`` exist and record exactly ``params``?"""
    path = Path(manifest_path)
    if not path.exists():
        return False
    recorded = read_json(path).get("params")
    return json.loads(json.dumps(params, sort_keys=True, default=_jsonable)) == recorded


def markdown_table(df, floatfmt: str = ".4g") -> str:
    """A GitHub-flavoured Markdown table of a DataFrame (a named index becomes columns)."""
    import pandas as pd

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


def write_table(df, directory: str | os.PathLike, name: str, floatfmt: str = ".4g") -> list[Path]:
    """``name.csv`` and ``name.md`` atomically."""
    directory = Path(directory)
    with atomic_path(directory / f"{name}.csv") as tmp:
        df.to_csv(tmp)
    with atomic_path(directory / f"{name}.md") as tmp:
        tmp.write_text(markdown_table(df, floatfmt))
    return [directory / f"{name}.csv", directory / f"{name}.md"]
