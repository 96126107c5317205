"""Speed benchmarks, printed as figures (never asserted in tests: machines are shared).

    python -m uarl.bench            # everything
    python -m uarl.bench sim data   # some sections
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np


def _rate(n: int, seconds: float) -> float:
    return n / seconds if seconds > 0 else float("nan")


def bench_sim(steps: int = 1500) -> None:
    from uarl.expert import IDMExpert
    from uarl.sim import make_env

    print("== scenario (uarl/Town-v0, 64x64 camera, one process) ==")
    for map_name in ("track", "large", "oval"):
        env = make_env(map_name)
        expert = IDMExpert()
        env.reset(seed=0)
        for label, policy in (("fixed action", lambda e: np.array([0.2, 0.0], np.float32)), ("IDM expert", expert)):
            env.reset(seed=0)
            t = time.perf_counter()
            for _ in range(steps):
                _, _, term, trunc, _ = env.step(policy(env))
                if term or trunc:
                    env.reset()
            print(f"  {map_name:6s} {label:12s} {_rate(steps, time.perf_counter() - t):7.1f} steps/s (goal >= 200)")


def bench_data(episodes_per_map: int = 12) -> None:
    from uarl.data import CollectConfig, collect

    cores = os.cpu_count() or 1
    print(f"== expert collection ({episodes_per_map} episodes per map, 3 maps) ==")
    rates = {}
    for workers in sorted({1, cores}):
        cfg = CollectConfig(episodes_per_map=episodes_per_map, workers=workers)
        t = time.perf_counter()
        n = len(collect(cfg, progress=False))
        rates[workers] = _rate(n, time.perf_counter() - t)
        print(f"  workers={workers}: {rates[workers]:7.1f} samples/s ({n} samples)")
    if cores > 1:
        print(f"  parallel / single = {rates[cores] / rates[1]:.2f}x on {cores} cores (goal >= 1.7x on 2)")


SECTIONS = {"sim": bench_sim, "data": bench_data}


def main(argv: list[str]) -> int:
    names = argv or list(SECTIONS)
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        print(f"unknown sections {unknown}; known: {list(SECTIONS)}", file=sys.stderr)
        return 2
    for n in names:
        SECTIONS[n]()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
