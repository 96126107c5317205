"""The executed notebooks of a profile as a static HTML site (nbconvert), viewable offline.

    python -m uarl.report --profile paper      # make report: build/paper/report/index.html

One page per executed notebook under ``build/<profile>/notebooks/`` (images embedded, so a page
is one self-contained file) and an index linking them with each notebook's title. A notebook run with
``-p`` overrides (``<name>.p-<digest>.ipynb``) is shown, the latest one, saying so; notebooks that were not
executed yet are listed as such (``make paper`` runs them all; ``make figures`` runs 07). Every notebook is
read before anything is written, so an unreadable one is an error naming it and leaves the report as it was.
Progress bars show their end state, not every update, and as output, not as an error; the warnings of the
machine that ran them (tqdm's "IProgress not found", with its paths) are left out.
"""

from __future__ import annotations

import argparse
import html
import json
import re
import sys
from pathlib import Path

from uarl import artifacts
from uarl.notebook import notebook_names
from uarl.paths import paths


def _title(nb) -> str:
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            for line in cell.source.splitlines():
                if line.startswith("# "):
                    return line[2:].strip()
    return ""


MACHINE_WARNINGS = re.compile(r"IProgress not found|TqdmWarning|ipywidgets|warnings\.warn\(|^\s*from \.autonotebook")
"""stderr lines that are the executing machine's warnings (and name its paths), not the study's output."""


def clean_outputs(nb) -> None:
    """Every stream output as a reader should see it: a progress bar's updates (carriage returns) down to its end
    state, the machine's warnings out, and progress shown as output (stdout) rather than an error."""
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        keep = []
        for out in cell.get("outputs", []):
            if out.get("output_type") == "stream":
                lines = [ln.rsplit("\r", 1)[-1] for ln in out["text"].split("\n")]
                lines = [ln for ln in lines if not MACHINE_WARNINGS.search(ln)]
                text = "\n".join(lines)
                if not text.strip():
                    continue
                if out["name"] == "stderr" and not re.search(r"Error|Traceback|error:", text):
                    out["name"] = "stdout"
                out["text"] = text
            keep.append(out)
        cell["outputs"] = keep


def _executed(P, name: str):
    """(the executed notebook of ``name``, its overrides or None): the plain run's, else the latest -p run's."""
    plain = P.notebooks / f"{name}.ipynb"
    if plain.exists():
        return plain, None
    runs = sorted(P.notebooks.glob(f"{name}.p-*.ipynb"), key=lambda f: f.stat().st_mtime)
    return (runs[-1], True) if runs else (None, None)


def build(profile: str) -> Path:
    import nbformat
    from nbconvert import HTMLExporter

    from uarl.paths import ROOT

    known = sorted(p.stem for p in (ROOT / "params").glob("*.yaml"))
    if profile not in known:  # before anything is created
        raise ValueError(f"profile={profile!r}: no params/{profile}.yaml; allowed: {known}")
    P = paths(profile)
    out = P.root / "report"
    exporter = HTMLExporter(template_name="lab")
    exporter.embed_images = True
    rows, pages = [], {}
    for name in notebook_names():
        src, with_overrides = _executed(P, name)
        if src is None:
            rows.append(f"<li>{html.escape(name)}: not executed yet (<code>python -m uarl.notebook {name} "
                        f"--profile {profile}</code>)</li>")
            continue
        try:
            nb = nbformat.read(src, as_version=4)
        except (json.JSONDecodeError, nbformat.reader.NotJSONError, nbformat.ValidationError, UnicodeDecodeError,
                KeyError, AttributeError) as e:
            raise ValueError(f"{src}: not a readable executed notebook ({type(e).__name__}: {str(e).splitlines()[0][:120]}); "
                             f"run it again (python -m uarl.notebook {name} --profile {profile}); the report is unchanged") from None
        clean_outputs(nb)
        pages[name], _ = exporter.from_notebook_node(nb)
        note = ""
        if with_overrides:
            params = nb.metadata.get("papermill", {}).get("parameters", {}).get("overrides", {})
            note = f" (run with overrides {html.escape(json.dumps(params, sort_keys=True))}: {html.escape(src.name)})"
        rows.append(f'<li><a href="{name}.html">{html.escape(name)}</a>: {html.escape(_title(nb))}{note}</li>')
    if not pages:
        raise FileNotFoundError(f"no executed notebook under {P.notebooks}: run make paper (every notebook) or "
                                f"make figures (07) first, or make smoke and python -m uarl.report --profile smoke")
    out.mkdir(parents=True, exist_ok=True)
    for name, body in pages.items():  # every page read and rendered: now written, each atomically
        with artifacts.atomic_path(out / f"{name}.html") as tmp:
            tmp.write_text(body)
    index = (f"<!doctype html><html><head><meta charset='utf-8'><title>uarl: {html.escape(profile)} profile</title></head>"
             f"<body><h1>uarl: the {html.escape(profile)} profile's notebooks</h1><ul>{''.join(rows)}</ul></body></html>\n")
    with artifacts.atomic_path(out / "index.html") as tmp:
        tmp.write_text(index)
    return out / "index.html"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--profile", default="paper")
    args = ap.parse_args(argv)
    try:
        index = build(args.profile)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {index}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
