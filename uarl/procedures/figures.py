"""Every study's figures and tables from its committed run records alone (``make figures``): no data,
networks or training.

    python -m uarl.procedures.figures [--seeds "[0,1,2]"] [--jobs 2]

The studies are independent (each its own records, build folder and figures folder), so they run side by
side, one notebook process each, ``--jobs`` at a time (the longest first); within a study its notebooks
run in order. One line per notebook with its time; a notebook that fails stops the rest and prints the
tail of its output (the whole output is in ``build/<profile>/figures.log``).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

from uarl.paths import BUILD, ROOT
from uarl.procedures import failed

# (profile, its notebooks in order), the longest first (07 at paper reads 10 million logged steps)
STUDIES = (("paper", ("07_results", "08_competence")), ("v1", ("07_results",)),
           ("paper_sac", ("07_results", "08_competence")))
ALWAYS = ("v1",)
"""Studies rebuilt even without a record in the checkout (their notebooks say what is missing)."""


def has_records(profile: str) -> bool:
    return any((ROOT / "results" / profile / "runs").glob("*/manifest.json"))


def plan(seeds: str | None = None) -> tuple[list[tuple[str, list[list[str]]]], list[str]]:
    """(profile, the ``uarl.notebook`` argument lists of its notebooks in order) of every study to rebuild,
    and the profiles left out for want of committed records. ``seeds`` (a YAML list) restricts the second
    edition's 07 (``run.seeds``, recorded in its manifest)."""
    todo, skipped = [], []
    for profile, notebooks in STUDIES:
        if profile not in ALWAYS and not has_records(profile):
            skipped.append(profile)
            continue
        steps = []
        for nb in notebooks:
            args = [nb, "--profile", profile]
            if seeds and nb == "07_results" and profile not in ALWAYS:
                args += ["-p", "run.seeds", seeds]
            steps.append(args)
        todo.append((profile, steps))
    return todo, skipped


class Failed(RuntimeError):
    pass


def run_study(profile: str, steps: list[list[str]], stop: threading.Event, say) -> None:
    log = BUILD / profile / "figures.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "w") as out:
        for args in steps:
            if stop.is_set():
                return
            t = time.time()
            proc = subprocess.run([sys.executable, "-m", "uarl.notebook", *args], stdout=out, stderr=subprocess.STDOUT,
                                  cwd=ROOT)
            if proc.returncode != 0:
                stop.set()
                out.flush()
                tail = "\n".join(log.read_text().splitlines()[-25:])
                raise Failed(f"figures: {args[0]} at {profile} failed (status {proc.returncode}; {log}):\n{tail}")
            say(f"figures: {args[0]} at {profile} ({time.time() - t:.0f} s)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default=None, help='restrict the second edition\'s 07 to these seeds, e.g. "[0,1,2]"')
    ap.add_argument("--jobs", type=int, default=2, help="studies rebuilt at once (default 2: this project's machines "
                                                        "have 2 cores)")
    args = ap.parse_args(argv)
    if args.jobs < 1:
        return failed(ValueError(f"--jobs={args.jobs}: must be at least 1"))
    todo, skipped = plan(args.seeds)
    for p in skipped:
        print(f"figures: {p} has no committed run yet: its figures were not rebuilt")
    lock, stop, t0 = threading.Lock(), threading.Event(), time.time()

    def say(line):
        with lock:
            print(line, flush=True)

    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run_study, p, steps, stop, say) for p, steps in todo]
        errors = [f.exception() for f in futures]
    broken = [e for e in errors if e is not None]
    for e in broken:
        print(e, file=sys.stderr)
    if broken:
        return 1
    print(f"figures: {len(todo)} studies in {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
