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


def bench_mc(states: int = 64, width: int = 32) -> None:
    import torch

    from uarl.model import ResNet18Dropout
    from uarl.uncertainty import MCConfig, mc_predict, mc_predict_loop

    torch.manual_seed(0)
    model = ResNet18Dropout(0.3, width=width).eval()
    images = (torch.rand(states, 3, 64, 64) * 255).to(torch.uint8).numpy()
    print(f"== MC dropout ({states} states, ResNet18-dropout width {width}, {torch.get_num_threads()} threads) ==")
    for N in (10, 20):
        cfg = MCConfig(0.3, N)
        mc_predict(model, images[:8], cfg)  # warm-up
        t = time.perf_counter()
        mc_predict(model, images, cfg, batch_size=states)
        batched = _rate(states, time.perf_counter() - t)
        t = time.perf_counter()
        for i in range(states):  # Algorithm 1 as written: N single passes per state
            mc_predict_loop(model, images[i : i + 1], cfg)
        loop = _rate(states, time.perf_counter() - t)
        print(f"  N={N:2d}: batched {batched:7.1f} states/s, loop {loop:7.1f} states/s, ratio {batched / loop:.2f}x (goal >= 3x at N=20)")


def bench_rl(steps: int = 400, width: int = 32) -> None:
    import shutil
    import tempfile
    from pathlib import Path
    from types import SimpleNamespace

    import torch

    from uarl import artifacts, config, rl
    from uarl.imitation import member_file, save_checkpoint
    from uarl.model import ResNet18Dropout

    print(f"== DDPG training steps/s, baseline vs uncertainty-aware ({steps} steps each, IL width {width}, N=20) ==")
    study = config.validate({"run": {"total_steps": steps + 100, "checkpoint_every": 10**9},
                             "ddpg": {"learning_starts": 100, "buffer_size": 2000}})
    with tempfile.TemporaryDirectory() as d:
        il = artifacts.Artifact(root=Path(d), name="il", kind="imitation", params={"bench": True})
        il.ensure(lambda out: save_checkpoint(ResNet18Dropout(0.3, width=width), study.il, out / member_file(0)))
        P = SimpleNamespace(profile="bench", rl=Path(d) / "rl", require_clean=False)
        rates = {}
        for spec in rl.specs(study, P, il, il):
            torch.manual_seed(0)
            out = rl.run(spec, threads=1)
            man = spec.artifact.manifest()
            rates[spec.condition.name] = _rate(man["steps"], man["seconds"])
            print(f"  {spec.condition.name:18s} {rates[spec.condition.name]:6.1f} steps/s (one thread)")
            shutil.rmtree(out)
        a, b = list(rates)
        print(f"  {b} / {a} = {rates[b] / rates[a]:.2f}x")


SECTIONS = {"sim": bench_sim, "data": bench_data, "mc": bench_mc, "rl": bench_rl}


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
