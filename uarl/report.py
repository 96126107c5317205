"""The executed notebooks of a profile as a static HTML site (nbconvert), viewable offline.

    python -m uarl.report --profile paper      # make report: build/paper/report/index.html

One page per executed notebook under ``build/<profile>/notebooks/`` (images embedded, so a page
is one self-contained file) and an index linking them with each notebook's title. Notebooks
that were not executed yet are listed as such (``make paper`` runs them all; ``make figures``
runs 07).
"""

from __future__ import annotations

import argparse
import html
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
    rows, made = [], 0
    for name in notebook_names():
        src = P.notebooks / f"{name}.ipynb"
        if not src.exists():
            rows.append(f"<li>{html.escape(name)}: not executed yet (<code>python -m uarl.notebook {name} "
                        f"--profile {profile}</code>)</li>")
            continue
        nb = nbformat.read(src, as_version=4)
        body, _ = exporter.from_notebook_node(nb)
        out.mkdir(parents=True, exist_ok=True)
        with artifacts.atomic_path(out / f"{name}.html") as tmp:
            tmp.write_text(body)
        made += 1
        rows.append(f'<li><a href="{name}.html">{html.escape(name)}</a>: {html.escape(_title(nb))}</li>')
    if not made:
        raise FileNotFoundError(f"no executed notebook under {P.notebooks}: run make paper (every notebook) or "
                                f"make figures (07) first, or make smoke and python -m uarl.report --profile smoke")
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
