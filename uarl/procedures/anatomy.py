"""How a tuning configuration's final policies end their evaluation episodes: no training.

    python -m uarl.procedures.anatomy ROUND CONFIG [--seeds 100,101]   # results/tuning/anatomy/<round>_<config>.*

Each final policy (its record's ``policy.pt``) drives the fixed evaluation episodes (``competence.evaluate`` with
``anatomy=True``); every episode is named by how it ended (``ending``: success, a limit short of
150 m, off road, or a collision by where the object hit stood and whether it moved), with the braking in its last
second. Written: ``<round>_<config>.csv`` (one row per episode), ``<round>_<config>_summary.{csv,md}`` (per map:
the share of each ending; per collision kind: the share that braked in the last second, the mean speed 1 s
before and at impact), ``<round>_<config>.png`` and ``<round>_<config>.json`` (the manifest).
"""

from __future__ import annotations

import argparse

import pandas as pd
from tqdm.auto import tqdm

from uarl import artifacts
from uarl.procedures import USER_ERRORS, failed
from uarl.procedures import tuning
from uarl.procedures.deployment import tuning_policies
from uarl.rl import competence

STANDING_SPEED = 0.5
"""[m/s] an object hit slower than this stood still (a parked car, or traffic stopped behind one)."""
SHORT = f"a limit, < {competence.SUCCESS_DISTANCE:g} m"
ENDINGS = ["success", SHORT, "off road", "hit a standing object ahead", "hit a moving vehicle ahead",
           "hit a standing object alongside", "hit a moving vehicle alongside", "hit from behind"]
"""How an evaluation episode ended (``ending``), in the order plots and tables list them."""


def ending(episodes: pd.DataFrame) -> pd.Series:
    """Per episode of ``competence.evaluate(anatomy=True)``: one of ``ENDINGS``. A collision is named by where the object hit
    stood (``hit_where``) and, ahead or alongside, whether it stood still (``STANDING_SPEED``)."""
    missing = [c for c in ("hit_where", "hit_speed") if c not in episodes]
    if missing:
        raise ValueError(f"ending: the episodes lack {missing}: evaluate them with anatomy=True")
    out = pd.Series(SHORT, index=episodes.index, dtype=object)
    out[competence.success(episodes)] = "success"
    out[episodes["termination"] == "off_road"] = "off road"
    hit = episodes["termination"] == "collision"
    ahead, standing = episodes["hit_where"] == "ahead", episodes["hit_speed"].astype(float) < STANDING_SPEED
    out[hit & ahead & standing] = "hit a standing object ahead"
    out[hit & ahead & ~standing] = "hit a moving vehicle ahead"
    beside = episodes["hit_where"] == "alongside"
    out[hit & beside & standing] = "hit a standing object alongside"
    out[hit & beside & ~standing] = "hit a moving vehicle alongside"
    out[hit & (episodes["hit_where"] == "behind")] = "hit from behind"
    return out


def summary(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per map (and all maps): the share of episodes of each ``ENDINGS``; for collisions, how many braked
    in the last ``ANATOMY_STEPS`` steps and the mean speed before and at impact."""
    e = episodes.assign(ending=ending(episodes))
    rows = []
    for m, g in [*e.groupby("map", sort=False), ("all", e)]:
        hits = g[g["termination"] == "collision"]
        row = {"map": m, "episodes": len(g), **{k: float((g["ending"] == k).mean()) for k in ENDINGS},
               "collisions": len(hits),
               "collisions_braking_last_s": float((hits["braking_steps"] > 0).mean()) if len(hits) else float("nan"),
               "collision_speed_1s_before": float(hits["speed_before"].mean()) if len(hits) else float("nan"),
               "collision_impact_speed": float(hits["impact_speed"].mean()) if len(hits) else float("nan")}
        rows.append(row)
    return pd.DataFrame(rows)


def plot(table: pd.DataFrame, path, title: str = "") -> None:
    """One stacked bar per map: the share of its episodes that ended each way."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = ["#2a9d8f", "#e9c46a", "#8d6e63", "#d62828", "#f4a261", "#6d597a", "#b5838d", "#457b9d"]
    fig, ax = plt.subplots(figsize=(7, 3.8))
    bottom = pd.Series(0.0, index=table.index)
    for k, c in zip(ENDINGS, colors):
        ax.bar(table["map"], table[k], bottom=bottom, color=c, label=k)
        bottom += table[k]
    ax.set(ylabel="share of evaluation episodes", ylim=(0, 1))
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    artifacts.write_figure(fig, path)


def main(argv=None) -> int:
    """``python -m uarl.procedures.anatomy ROUND CONFIG``: the anatomy of that configuration's evaluation episodes."""
    ap = argparse.ArgumentParser(prog="python -m uarl.procedures.anatomy", description=__doc__.split("\n")[0])
    ap.add_argument("round")
    ap.add_argument("config")
    ap.add_argument("--episodes-per-map", type=int, default=10)
    ap.add_argument("--seeds", default=None, help="only these seeds' policies, e.g. 100,101")
    args = ap.parse_args(argv)
    try:
        if args.episodes_per_map < 1:
            raise ValueError(f"--episodes-per-map={args.episodes_per_map}: give at least 1")
        commit = artifacts.require_committed("results/tuning/anatomy")
        seeds = None if args.seeds is None else [int(x) for x in args.seeds.split(",")]
        policies = tuning_policies(args.round, args.config, seeds)
        rows = []
        for run, policy, spec in policies:
            s = spec.study
            maps = list(dict.fromkeys([*s.env.train_maps, s.env.heldout_map]))
            with tqdm(total=len(maps) * args.episodes_per_map, desc=policy.name) as bar:
                e = competence.evaluate(policy, maps, args.episodes_per_map, s.env.image_size,
                                        s.env.env_kwargs(s.run.duration), progress=bar.update, anatomy=True)
            rows.append(e.assign(run=run, seed=spec.seed))
        episodes = pd.concat(rows, ignore_index=True)
        episodes["ending"] = ending(episodes)
        table = summary(episodes)
        out, name = tuning.TUNING / "anatomy", f"{args.round}_{args.config}"
        out.mkdir(parents=True, exist_ok=True)
        with artifacts.atomic_path(out / f"{name}.csv") as tmp:
            episodes.to_csv(tmp, index=False, float_format=artifacts.CSV_FLOAT)
        artifacts.write_table(table, out, f"{name}_summary")
        plot(table, out / f"{name}.png", title=f"How {args.config}'s final policies end\n({args.round}; "
                                                f"{len(policies)} seeds x {args.episodes_per_map} episodes per map)")
        artifacts.write_json(out / f"{name}.json", artifacts.manifest(
            "anatomy", {"round": args.round, "config": args.config, "episodes_per_map": args.episodes_per_map,
                        "seeds": sorted(int(x) for x in episodes["seed"].unique())}, None,
            runs=sorted(episodes["run"].unique()), git_commit=commit))
        print(table.to_string(index=False))
    except USER_ERRORS as e:
        return failed(e)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
