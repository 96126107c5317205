"""Build (or reuse) a profile's perception network and print its held-out accuracy per affordance.

    python -m uarl.perception build --profile v1            # build/<profile>/perception/perception-<key>/
    python -m uarl.perception build --profile v1 --publish  # and commit-ready under results/perception/

A published copy is what every later run reads (``uarl.stages.Stages.perception``), on any machine.
"""

from __future__ import annotations

import argparse
import sys

from uarl import artifacts, config, records
from uarl.artifacts import ArtifactError


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m uarl.perception", description=__doc__.split("\n")[0])
    ap.add_argument("cmd", choices=["build"])
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("-p", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"),
                    help="override a parameter (YAML value), e.g. -p perception.epochs 20")
    ap.add_argument("--publish", action="store_true", help="copy the artifact to results/perception/ (to commit)")
    args = ap.parse_args(argv)
    try:
        import pandas as pd

        from uarl.perception.model import METRICS, build
        from uarl.stages import Stages

        names = [k for k, _ in args.p]
        twice = sorted({k for k in names if names.count(k) > 1})
        if twice:
            raise config.ConfigError(f"-p: {twice} given twice; give each parameter once")
        overrides = {k: config.parse_override(v) for k, v in args.p}
        S = Stages(args.profile, overrides)
        art = S.perception
        if not art.is_valid():
            art.ensure(lambda d: build(S.study, d))
        print(f"perception network: {art.dir}")
        if args.publish and art.root != records.perception_root():
            print(f"published: {records.publish_perception(art)}")
        with pd.option_context("display.width", 200):
            print(pd.read_csv(art.path(METRICS)).round(3).to_string(index=False))
    except (ValueError, ArtifactError, config.ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
