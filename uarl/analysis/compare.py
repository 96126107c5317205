"""Learning of DDPG configurations compared at equal transitions (the first comparison's table).

    python -m uarl.analysis.compare --profile paper --out figures/learning_comparison \\
        reference=build/paper/rl/baseline_seed*-<key> new=build/other/baseline_seed*

Each argument ``variant=GLOB`` names finished run folders (verified artifacts); every run
must have the same ``total_steps``. Per variant: seeds, the last-tenth distance per episode
as a multiple of the random policy's (the learned-to-drive check, bar 3x), how many seeds
pass, the collapse after ``learning_starts`` (lowest 500-step mean distance per episode
after it, as a multiple of the mean before it), collisions per episode, off-road rate and
the steady-state CPU ms per transition from the manifests. Writes ``<out>.csv``/``.md`` and
``<out>_curves.png`` (distance per episode, mean over seeds, 500-step bins).
"""

from __future__ import annotations

import argparse
import glob
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from uarl import artifacts

BIN = 500


def _run(folder: Path) -> tuple[dict, pd.DataFrame]:
    path = folder / artifacts.MANIFEST
    if not path.exists():
        raise artifacts.ArtifactError(f"{folder}: no {artifacts.MANIFEST}, not a finished run")
    man = artifacts.read_json(path)
    for name, sha in man["files"].items():
        if name.endswith(".csv") and artifacts.sha256_file(folder / name) != sha:
            raise artifacts.ArtifactError(f"{folder / name}: its hash does not match the manifest")
    ep = pd.read_csv(folder / "episodes.csv")
    return man, ep


def per_run(folder: Path, random_distance: float, bar: float = 3.0) -> dict:
    man, ep = _run(folder)
    p = man["params"]
    total, starts = int(p["run"]["total_steps"]), int(p["ddpg"]["learning_starts"])
    last = ep[ep["end_step"] > 0.9 * total]
    before = ep[ep["end_step"] <= starts]["distance"].mean()
    after = ep[ep["end_step"] > starts]
    binned = after.groupby(after["end_step"] // BIN)["distance"].mean()
    ratio = last["distance"].mean() / random_distance
    return {"run": folder.name, "seed": int(p["seed"]), "condition": p["condition"]["name"], "total_steps": total,
            "encoder": p["ddpg"].get("encoder", "cnn"), "actor_warmup": p["ddpg"].get("actor_warmup", 0),
            "risk_every": p["run"].get("risk_every", 1), "commit": man.get("git_commit"),
            "last_tenth_distance": last["distance"].mean(), "ratio_to_random": ratio, "learned_to_drive": bool(ratio >= bar),
            "collapse": float(binned.min() / before) if len(binned) and before > 0 else np.nan,
            "mean_distance": ep["distance"].mean(), "collisions_per_episode": ep["collision"].mean(),
            "off_road_rate": (ep["termination"] == "off_road").mean(),
            "cpu_ms_per_transition": man.get("cpu_ms_per_transition", np.nan)}


def table(variants: dict[str, list[Path]], random_distance: float) -> tuple[pd.DataFrame, pd.DataFrame]:
    runs = pd.DataFrame([{"variant": v, **per_run(f, random_distance)} for v, folders in variants.items() for f in folders])
    if runs.empty:
        raise ValueError("no runs given")
    if runs["total_steps"].nunique() != 1:
        raise ValueError(f"runs of different lengths {sorted(runs['total_steps'].unique())}: compare at equal transitions")
    g = runs.groupby("variant", sort=False)
    summary = pd.DataFrame({
        "seeds": g.size(), "learned_to_drive": g["learned_to_drive"].sum(),
        "ratio_to_random_mean": g["ratio_to_random"].mean(), "ratio_to_random_min": g["ratio_to_random"].min(),
        "collapse_mean": g["collapse"].mean(), "mean_distance": g["mean_distance"].mean(),
        "collisions_per_episode": g["collisions_per_episode"].mean(), "off_road_rate": g["off_road_rate"].mean(),
        "cpu_ms_per_transition": g["cpu_ms_per_transition"].median(),
    })
    return runs, summary


def curves(variants: dict[str, list[Path]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from uarl.analysis import plots

    fig, ax = plt.subplots(figsize=(7, 3.8))
    for v, folders in variants.items():
        per_seed = []
        for f in folders:
            ep = pd.read_csv(f / "episodes.csv")
            per_seed.append(ep.groupby(ep["end_step"] // BIN)["distance"].mean())
        m = pd.concat(per_seed, axis=1)
        x = (m.index + 0.5) * BIN
        ax.plot(x, m.mean(axis=1), label=f"{v} ({len(folders)} seeds)")
        ax.fill_between(x, m.min(axis=1), m.max(axis=1), alpha=0.15)
    ax.set_xlabel("transitions")
    ax.set_ylabel(f"distance per episode (m, {BIN}-step bins)")
    ax.set_title("Learning at equal transitions (band: min-max over seeds)")
    ax.legend(fontsize=8)
    plots.save(fig, path.parent, path.name)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m uarl.analysis.compare", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("variants", nargs="+", help="variant=GLOB of run folders")
    ap.add_argument("--random-distance", type=float, required=True, help="the random policy's mean distance per episode (m)")
    ap.add_argument("--out", default="figures/learning_comparison")
    a = ap.parse_args(argv)
    variants = {}
    for arg in a.variants:
        name, _, pattern = arg.partition("=")
        folders = sorted(Path(p) for p in glob.glob(pattern) if Path(p).is_dir())
        if not name or not folders:
            print(f"{arg!r}: give variant=GLOB matching finished run folders", file=sys.stderr)
            return 2
        variants[name] = folders
    runs, summary = table(variants, a.random_distance)
    out = Path(a.out)
    artifacts.write_table(summary, out.parent, out.name)
    artifacts.write_table(runs.set_index(["variant", "seed"]), out.parent, out.name + "_runs")
    curves(variants, out.parent / (out.name + "_curves"))
    print(summary.round(3).to_string())
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
