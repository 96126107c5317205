"""Execute a study notebook with papermill under a profile's parameters.

    python -m uarl.notebook 01_data --profile smoke

reads ``notebooks/01_data.py`` (jupytext percent format), converts it to ``.ipynb`` with
the ``uarl`` kernel, and executes it with papermill into ``build/<profile>/notebooks/``.
Every notebook declares two parameters, ``profile`` and ``overrides`` (dotted names ->
values); it builds the whole validated study with ``uarl.config.load(profile, overrides)``.
The runner validates the same study *before* starting the kernel, so a bad profile, a
misspelt or mistyped parameter fails at once, naming the file, the parameter and what
is allowed. The paper profile runs only from a committed work tree.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from uarl import artifacts, config
from uarl import paths as paths_module
from uarl.artifacts import ArtifactError
from uarl.config import ConfigError, parse_override
from uarl.paths import ROOT, paths

NOTEBOOKS = ROOT / "notebooks"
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


RENAMED = {"05_ddpg": "05_train"}
"""Old notebook names and the new ones (the old name is refused with the new one; results written under the old
name, such as a first-study manifest ``05_ddpg.json``, keep it)."""


def run(name: str, profile: str, overrides: dict | None = None, log_output: bool = True) -> Path:
    import jupytext
    import papermill as pm

    source = NOTEBOOKS / f"{name}.py"
    if name in RENAMED:
        raise FileNotFoundError(f"notebook={name!r} is now {RENAMED[name]!r} (it trains any algorithm, not only DDPG): "
                                f"python -m uarl.notebook {RENAMED[name]} ...")
    if not source.exists():
        raise FileNotFoundError(f"notebook={name!r}: no {source}; known: {notebook_names()}")
    declared = declared_parameters(source)
    if set(declared) != {"profile", "overrides"}:
        raise ValueError(f"{source}: the parameters cell must declare exactly profile and overrides, found {sorted(declared)}")
    overrides = dict(overrides or {})
    study = config.load(profile, overrides)  # validates everything before any work
    P = paths(profile)
    if P.require_clean:
        artifacts.require_clean_tree(profile)
    params = {"profile": profile, "overrides": overrides}
    out_dir = P.notebooks
    out_dir.mkdir(parents=True, exist_ok=True)
    nb = jupytext.read(source)
    nb.metadata["kernelspec"] = {"name": KERNEL, "display_name": "Python (uarl)", "language": "python"}
    nb.metadata.setdefault("language_info", {"name": "python"})
    tag = f".{os.getpid()}"  # every runner its own working files: two runners never share one
    source_ipynb = out_dir / f".{name}{tag}.source.ipynb"
    jupytext.write(nb, source_ipynb)
    # The plain output is make's stamp of a run with the profile's own parameters; a run with
    # overrides writes its own and withdraws that stamp (the figures now come from the
    # override), so that make runs the notebook again.
    output = out_dir / (f"{name}.ipynb" if not overrides else f"{name}.p-{artifacts.digest(overrides)[:8]}.ipynb")
    failed = out_dir / f"{name}.failed{tag}.ipynb"
    running = out_dir / f".{name}{tag}.running.ipynb"
    before = _snapshot(P.figures)
    os.environ["UARL_BUILD"] = str(paths_module.BUILD)  # the kernel runs in notebooks/: a relative path would move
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
    except BaseException as e:
        # nothing half-done under the final name; the partial notebook is kept for debugging (a kernel that died
        # leaves none: then the notebook as it was started, so the failure still has a file to look at)
        if running.exists():
            os.replace(running, failed)
            e.failed_notebook = failed
        elif source_ipynb.exists():
            os.replace(source_ipynb, failed)
            e.failed_notebook = failed
        raise
    finally:
        source_ipynb.unlink(missing_ok=True)
    if overrides:
        (out_dir / f"{name}.ipynb").unlink(missing_ok=True)
    os.replace(running, output)
    written = {f: artifacts.sha256_file(P.figures / f) for f, t in sorted(_snapshot(P.figures).items()) if before.get(f) != t}
    if P.require_clean:  # the tree may have changed while the notebook ran: never record a -dirty commit
        artifacts.require_clean_tree(profile)
    artifacts.write_json(P.figures / "manifests" / f"{name}.json", artifacts.manifest(
        "notebook_figures", study.model_dump(mode="json"), study.seed, notebook=name, profile=profile,
        overrides=overrides, figures=written))
    return output


def _snapshot(folder: Path) -> dict[str, int]:
    """File -> modification time of the figures and tables directly in ``folder``."""
    return {f.name: f.stat().st_mtime_ns for f in folder.glob("*") if f.is_file() and not f.name.startswith(".")} if folder.exists() else {}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("notebook", help=f"one of {notebook_names()}")
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("-p", "--param", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"),
                    help="override a parameter by its dotted name, e.g. -p algo.buffer_size 5000 (VALUE: YAML, then typed)")
    args = ap.parse_args(argv)
    from nbclient.exceptions import DeadKernelError
    from papermill.exceptions import PapermillExecutionError

    names = [k for k, _ in args.param]
    twice = sorted({k for k in names if names.count(k) > 1})
    if twice:  # the last would win silently (a key given twice in a params file is refused too)
        print(f"error: -p {', '.join(twice)}: given more than once; give each parameter once", file=sys.stderr)
        return 2
    overrides = {k: parse_override(v) for k, v in args.param}
    try:
        out = run(args.notebook, args.profile, overrides)
    except (ConfigError, ArtifactError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except DeadKernelError as e:  # killed (an out-of-memory kill, a signal): one line, not nbclient's traceback
        where = getattr(e, "failed_notebook", None)
        print(f"error: {args.notebook} (profile {args.profile!r}): the kernel died (killed by a signal or for memory)"
              + (f" [notebook: {where}]" if where else ""), file=sys.stderr)
        return 1
    except PapermillExecutionError as e:  # raised in the kernel: one line, the traceback is in the notebook
        where = getattr(e, "failed_notebook", None)
        print(f"error: {args.notebook} (profile {args.profile!r}): {e.ename}: {e.evalue}"
              + (f" [traceback: {where}]" if where else ""), file=sys.stderr)
        return 2 if e.ename in ("ConfigError", "ArtifactError", "FileNotFoundError", "ValueError") else 1
    print(f"wrote {out.relative_to(ROOT) if out.is_relative_to(ROOT) else out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
