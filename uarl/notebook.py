"""Execute a study notebook with papermill under a profile's parameters.

    python -m uarl.notebook 01_data --profile smoke

reads ``notebooks/01_data.py`` (jupytext percent format), converts it to ``.ipynb`` with
the ``uarl`` kernel, and executes it with papermill into ``build/<profile>/notebooks/``.
Parameters come from ``params/<profile>.yaml``: its ``common`` section (passed where the
notebook declares the name) merged with the notebook's own section (every key of which
must be a declared parameter: a typo fails before anything runs).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import yaml

from uarl.paths import ROOT, paths

NOTEBOOKS = ROOT / "notebooks"
PARAMS = ROOT / "params"
KERNEL = "uarl"


def notebook_names() -> list[str]:
    return sorted(p.stem for p in NOTEBOOKS.glob("[0-9][0-9]_*.py"))


def declared_parameters(source: Path) -> dict:
    """Names and default values of the notebook's ``parameters`` cell."""
    import jupytext

    nb = jupytext.read(source)
    cells = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
    if len(cells) != 1:
        raise ValueError(f"{source}: expected exactly one cell tagged 'parameters', found {len(cells)}")
    scope: dict = {}
    exec(cells[0].source, {}, scope)  # the parameters cell holds plain assignments
    return {k: v for k, v in scope.items() if not k.startswith("_")}


def profile_parameters(name: str, profile: str, declared: dict) -> dict:
    path = PARAMS / f"{profile}.yaml"
    if not path.exists():
        known = sorted(p.stem for p in PARAMS.glob("*.yaml"))
        raise FileNotFoundError(f"profile={profile!r}: no {path}; known profiles: {known}")
    spec = yaml.safe_load(path.read_text()) or {}
    common, own = spec.get("common", {}) or {}, spec.get(name, {}) or {}
    unknown = sorted(set(own) - set(declared))
    if unknown:
        raise ValueError(f"{path} [{name}]: {unknown} are not parameters of {name}; declared: {sorted(declared)}")
    params = {k: v for k, v in common.items() if k in declared}
    params.update(own)
    params["profile"] = profile
    return params


def run(name: str, profile: str, overrides: dict | None = None, log_output: bool = True) -> Path:
    import jupytext
    import papermill as pm

    source = NOTEBOOKS / f"{name}.py"
    if not source.exists():
        raise FileNotFoundError(f"notebook={name!r}: no {source}; known: {notebook_names()}")
    declared = declared_parameters(source)
    params = profile_parameters(name, profile, declared)
    params.update(overrides or {})
    out_dir = paths(profile).notebooks
    out_dir.mkdir(parents=True, exist_ok=True)
    nb = jupytext.read(source)
    nb.metadata["kernelspec"] = {"name": KERNEL, "display_name": "Python (uarl)", "language": "python"}
    nb.metadata.setdefault("language_info", {"name": "python"})
    source_ipynb = out_dir / f"{name}.source.ipynb"
    jupytext.write(nb, source_ipynb)
    output = out_dir / f"{name}.ipynb"
    failed = out_dir / f"{name}.failed.ipynb"
    running = out_dir / f".{name}.running.ipynb"
    try:
        pm.execute_notebook(
            str(source_ipynb),
            str(running),
            parameters=params,
            kernel_name=KERNEL,
            language="python",
            cwd=str(NOTEBOOKS),
            log_output=log_output,
            progress_bar=False,
            request_save_on_cell_execute=False,
        )
    except BaseException:
        # nothing half-done under the final name; the partial notebook is kept for debugging
        if running.exists():
            os.replace(running, failed)
            print(f"{name} failed under profile {profile!r}: see {failed}", file=sys.stderr)
        raise
    os.replace(running, output)
    failed.unlink(missing_ok=True)
    return output


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("notebook", help=f"one of {notebook_names()}")
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("-p", "--param", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"),
                    help="override a parameter (VALUE parsed as YAML)")
    args = ap.parse_args(argv)
    overrides = {k: yaml.safe_load(v) for k, v in args.param}
    out = run(args.notebook, args.profile, overrides)
    print(f"wrote {out.relative_to(ROOT) if out.is_relative_to(ROOT) else out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
