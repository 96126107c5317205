"""Tuning the agent on the baseline only, on seeds disjoint from the study's.

A *round* is a committed file ``results/tuning/rounds/<round>.yaml``::

    seeds: [100, 101, 102]            # >= 100: never a seed of the study (0-99)
    overrides: {run.eval_episodes_per_map: 10}   # shared by every configuration of the round
    configs:
      - {name: ddpg_v1, overrides: {}}
      - {name: sac_wide, overrides: {algo.name: sac, algo.net_arch: [256, 256]}}

Each configuration is the paper profile (``params/paper.yaml``) with the round's and its own
overrides (validated like any ``-p``), with one condition only, ``baseline`` (a risk condition is
never run or read while tuning). Its runs are ordinary DDPG-pipeline runs (``uarl.rl.train.run``:
same identity, logs and evaluation), built under ``build/tuning/rl`` and recorded, logs and
manifests only, under ``results/tuning/runs`` as each finishes; ``results/tuning/index.csv``
names the runs of each (round, config, seed). The rule that picks the winner is
``results/tuning/RULE.md``, committed before the last round.

    python -m uarl.procedures.tuning run round1        # train what has no record (2 at a time), record each
    python -m uarl.procedures.tuning summary           # results/tuning/summary.{csv,md}, learning_curves.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import yaml

from uarl import artifacts, config, encoders, pipeline, records
from uarl.paths import BUILD, ROOT
from uarl.procedures import USER_ERRORS, failed
from uarl.procedures import constraint
from uarl.rl import fanout
from uarl.rl.competence import RULE_RATES, goal, success, summarise
from uarl.stages import Stages

TUNING = ROOT / "results" / "tuning"
ROUNDS = TUNING / "rounds"
RUNS = TUNING / "runs"
INDEX = TUNING / "index.csv"
MIN_SEED = 100
"""Tuning seeds start here; the study's seeds stay below."""
BASE_PROFILE = "v1"
"""The tuning studies are the first study's parameters with the rounds' overrides."""
LATE = 0.9
"""Late training: episodes that end in the last tenth of the transitions."""


def _fail(msg: str) -> None:
    raise ValueError(msg)


def load_round(name: str) -> dict:
    """The round file, checked: seeds >= MIN_SEED, unique configuration names, overrides valid."""
    path = ROUNDS / f"{name}.yaml"
    if not path.exists():
        known = sorted(p.stem for p in ROUNDS.glob("*.yaml"))
        _fail(f"round={name!r}: no {path}; known rounds: {known}")
    spec = yaml.load(path.read_text(), Loader=config._UniqueKeyLoader) or {}
    allowed = {"seeds", "overrides", "configs", "note", "rule"}
    if not isinstance(spec, dict) or set(spec) - allowed:
        _fail(f"{path}: a mapping with keys {sorted(allowed)}, got {sorted(spec) if isinstance(spec, dict) else spec!r}")
    seeds = spec.get("seeds")
    if not seeds or any(not isinstance(s, int) or isinstance(s, bool) or s < MIN_SEED for s in seeds):
        _fail(f"{path}: seeds={seeds!r}: give integer seeds >= {MIN_SEED} (disjoint from the study's)")
    if spec.get("rule", 1) not in RULE_RATES:
        _fail(f"{path}: rule={spec.get('rule')!r}: the RULE.md version the round is scored by; allowed {sorted(RULE_RATES)}")
    names = [c.get("name") for c in spec.get("configs", [])]
    if not names or len(set(names)) != len(names) or any(not isinstance(n, str) for n in names):
        _fail(f"{path}: configs: give each configuration a unique name, got {names}")
    for c in spec["configs"]:
        if set(c) - {"name", "overrides"}:
            _fail(f"{path}: config {c['name']!r}: keys name and overrides only, got {sorted(c)}")
        bad = [k for k in (c.get("overrides") or {}) if k == "conditions" or k.startswith(("conditions", "run.seeds"))]
        if bad:
            _fail(f"{path}: config {c['name']!r}: {bad} cannot be overridden (tuning runs the baseline on the round's seeds)")
        study_of(spec, c, str(path))  # validated now, before any training
    return {"path": path, **spec}


def overrides_of(round_spec: dict, cfg: dict) -> dict:
    """The configuration's overrides of the paper profile: the round's, its own, the baseline only,
    the round's seeds."""
    return {**(round_spec.get("overrides") or {}), **(cfg.get("overrides") or {}),
                 "conditions": [{"name": "baseline", "role": "control"}], "run.seeds": list(round_spec["seeds"]),
                 "results.primary_treatment": None, "results.primary_controls": [],
                 "risk_study.policy_conditions": None, "risk_study.policy_seeds": None}


def study_of(round_spec: dict, cfg: dict, source: str = "round"):
    """The configuration's study (``overrides_of`` on the paper profile), validated."""
    try:
        return config.load(BASE_PROFILE, overrides_of(round_spec, cfg))
    except config.ConfigError as e:
        raise config.ConfigError(f"{source}: config {cfg['name']!r}: {e}") from None


def tuning_paths(require_clean: bool = True) -> SimpleNamespace:
    return SimpleNamespace(profile="tuning", rl=BUILD / "tuning" / "rl", records=RUNS, require_clean=require_clean)


def specs_of(round_spec: dict, require_clean: bool = True) -> list[tuple[str, object]]:
    """(config name, RunSpec) of every run of the round, reading the paper profile's IL networks."""
    out = []
    for cfg in round_spec["configs"]:
        # the paper profile's IL networks (their key does not depend on the algo or run sections), or the
        # perception network (``algo.encoder: perception``), whichever the configuration's runs read
        stages = Stages(BASE_PROFILE, overrides_of(round_spec, cfg))
        il = stages.il if "imitation" in stages.needs else None
        perception = stages.perception if "perception" in stages.needs else None
        for spec in pipeline.specs(stages.study, tuning_paths(require_clean), il, None, perception):
            out.append((cfg["name"], spec))
    return out


def write_index(round_name: str, named) -> None:
    rows = [{"round": round_name, "config": name, "seed": s.seed, "run": s.artifact.dir.name} for name, s in named]
    old = read_index() if INDEX.exists() else pd.DataFrame(columns=INDEX_COLUMNS)
    old = old[old["round"] != round_name]
    new = pd.concat([old, pd.DataFrame(rows)], ignore_index=True)
    INDEX.parent.mkdir(parents=True, exist_ok=True)
    with artifacts.atomic_path(INDEX) as tmp:
        new.to_csv(tmp, index=False)


def run_round(round_name: str, workers: int = 0) -> None:
    spec = load_round(round_name)
    named = specs_of(spec)
    write_index(round_name, named)
    runs = [s for _, s in named]
    # seed-major: a round cut short (a sitting that ends) has every configuration on its first seeds
    todo = sorted(records.plan(runs), key=lambda s: s.seed)
    print(f"round {round_name}: {len(runs)} runs, {len(runs) - len(todo)} recorded, {len(todo)} to train")
    fanout.train_and_record(todo, runs, workers=workers)


# --------------------------------------------------------------------------------------
# Summary
# --------------------------------------------------------------------------------------
INDEX_COLUMNS = ["round", "config", "seed", "run"]


def read_index() -> pd.DataFrame:
    """``index.csv``, every row complete (round, config, integer seed, a run name ending in its key), or an error
    naming the file and the first bad line."""
    try:
        index = pd.read_csv(INDEX, dtype={"round": str, "config": str, "run": str})
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise artifacts.ArtifactError(f"{INDEX}: not a readable index ({str(e).splitlines()[0]}); restore it "
                                      "(git checkout)") from None
    if list(index.columns) != INDEX_COLUMNS:
        raise artifacts.ArtifactError(f"{INDEX}: columns {list(index.columns)}, expected {INDEX_COLUMNS}; restore it")
    for i, r in index.iterrows():
        ok = all(isinstance(r[c], str) and r[c] for c in ("round", "config", "run")) and "-" in r["run"]
        try:
            ok = ok and float(r["seed"]).is_integer()
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise artifacts.ArtifactError(f"{INDEX}: line {i + 2} is incomplete or malformed ({r.to_dict()}); restore it "
                                          "(git checkout)")
    return index.astype({"seed": int})


def recorded_runs(interim: bool = False) -> pd.DataFrame:
    """The index's runs, each verified against its record (its manifest's key and every file's hash). A run the
    index names whose record is missing or does not verify is an error naming it; ``interim``: such runs are left
    out instead (a round in progress) and named in ``attrs["missing"]``, so that every output says it is interim."""
    if not INDEX.exists():
        return pd.DataFrame(columns=["round", "config", "seed", "run"])
    index = read_index()
    keep, missing = [], []
    for _, r in index.iterrows():
        d = RUNS / r["run"]
        try:
            records.verify(d, r["run"].rsplit("-", 1)[1])
            keep.append(True)
        except artifacts.ArtifactError as e:
            if not interim:
                raise artifacts.ArtifactError(f"{e} (round {r['round']}, config {r['config']}, seed {r['seed']}, listed in "
                                              f"{INDEX}); restore it (git checkout), train it again, or summarise "
                                              "the recorded runs only with --interim") from None
            keep.append(False)
            missing.append(f"{r['round']}/{r['config']} seed {r['seed']} ({r['run']})")
    out = index[keep].reset_index(drop=True)
    out.attrs["missing"] = missing
    return out


def run_summary(d: Path, total_steps: int) -> dict:
    ep = pd.read_csv(d / "episodes.csv")
    late = ep[ep["end_step"] > LATE * total_steps]
    man = artifacts.read_json(d / "manifest.json")
    return {**constraint.summarise(ep, total_steps, man["params"]["ddpg"].get("lagrangian")),
            "late_episodes": len(late), "late_distance": late["distance"].mean(),
            "late_off_road_rate": (late["termination"] == "off_road").mean(),
            "late_collision_rate": (late["termination"] == "collision").mean(),
            "late_limit_rate": late["termination"].isin(["distance", "time"]).mean(),
            "late_cost_per_km": constraint.damage_per_km(late),
            **training_safety(d, ep),
            "cpu_ms_per_transition": man.get("cpu_ms_per_transition", np.nan),
            "algo": man["params"]["ddpg"].get("name", "ddpg"), "encoder": man["params"]["ddpg"].get("encoder", encoders.DEFAULT)}


def training_safety(d: Path, ep: pd.DataFrame) -> dict:
    """What a run's training episodes cost (every one, from its first step): how many there were, how many ended
    in a collision and off the road, the collisions per km driven and their mean impact speed (m/s,
    ``collisions.csv``): the third edition's outcome lives there."""
    col = pd.read_csv(d / "collisions.csv") if (d / "collisions.csv").exists() else pd.DataFrame(columns=["speed"])
    km = ep["distance"].clip(lower=0).sum() / 1000.0 if len(ep) else 0.0
    n_coll = int((ep["termination"] == "collision").sum())
    return {"train_episodes": len(ep), "train_collisions": n_coll, "train_off_road": int((ep["termination"] == "off_road").sum()),
            "train_km": km, "train_collisions_per_km": n_coll / km if km > 0 else np.nan,
            "train_collision_speed": float(col["speed"].mean()) if len(col) else np.nan}


def round_rule(name: str) -> int:
    """The ``RULE.md`` version a round is scored by (its file's ``rule``; 1 for the rounds before version 2)."""
    path = ROUNDS / f"{name}.yaml"
    return int((yaml.safe_load(path.read_text()) or {}).get("rule", 1)) if path.exists() else 1


def summary(interim: bool = False) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per (round, config): seeds, the evaluation's competence per map (pooled over seeds), late-training rates and
    what training cost in collisions (``training_safety``). ``interim``: ``recorded_runs``'s."""
    runs = recorded_runs(interim)
    if runs.empty:
        raise ValueError(f"no recorded tuning run under {RUNS} (python -m uarl.procedures.tuning run <round>)")
    rules = {r: round_rule(r) for r in runs["round"].unique()}
    per_run, evals = [], []
    for _, r in runs.iterrows():
        d = RUNS / r["run"]
        man = artifacts.read_json(d / "manifest.json")
        total = int(man["params"]["run"]["total_steps"])
        per_run.append({"round": r["round"], "config": r["config"], "seed": r["seed"], "total_steps": total,
                        **run_summary(d, total)})
        if (d / "evaluation.csv").exists():
            ev = pd.read_csv(d / "evaluation.csv")
            ev["round"], ev["config"], ev["seed"] = r["round"], r["config"], r["seed"]
            evals.append(ev)
    per_run = pd.DataFrame(per_run)
    rows = []
    for (rnd, cfg), g in per_run.groupby(["round", "config"], sort=False):
        row = {"round": rnd, "config": cfg, "algo": g["algo"].iloc[0], "encoder": g["encoder"].iloc[0], "rule": rules[rnd],
               "seeds": len(g), "total_steps": g["total_steps"].iloc[0],
               **{c: g[c].mean() for c in ("late_distance", "late_off_road_rate", "late_collision_rate", "late_limit_rate",
                                           "late_cost_per_km", "cpu_ms_per_transition", "settled_cost_per_km",
                                           "settled_distance", "budget", "tracking_error", "multiplier_settled", "gains",
                                           "train_episodes", "train_collisions", "train_off_road", "train_collisions_per_km",
                                           "train_collision_speed")}}
        ev = [e for e in evals if e["round"].iloc[0] == rnd and e["config"].iloc[0] == cfg]
        if ev:
            ev = pd.concat(ev)
            t = summarise(ev, by=("map",))
            maps = list(t["map"])
            man = artifacts.read_json(RUNS / runs[(runs["round"] == rnd) & (runs["config"] == cfg)]["run"].iloc[0] / "manifest.json")
            train_maps, heldout = man["params"]["env"]["train_maps"], man["params"]["env"]["heldout_map"]
            for _, m in t.iterrows():
                for c in ("success_rate", "limit_rate", "off_road_rate", "collision_rate", "distance_per_episode"):
                    row[f"eval_{m['map']}_{c}"] = m[c]
            if set(train_maps) <= set(maps) and heldout in maps:
                row.update(goal(t, train_maps, heldout, rules[rnd]))
            # the winner rule's score: each seed's lowest training-map rate (RULE.md version 1: limit, 2: success),
            # averaged over seeds
            ev = ev.assign(success=success(ev))
            outcome = "limit" if rules[rnd] == 1 else "success"
            per_seed = ev[ev["map"].isin(train_maps)].groupby(["seed", "map"])[outcome].mean().groupby("seed").min()
            row["score"] = per_seed.mean()
            row["score_sd"] = per_seed.std(ddof=1) if len(per_seed) > 1 else np.nan
        rows.append(row)
    table = pd.DataFrame(rows)
    table.attrs["missing"] = per_run.attrs["missing"] = runs.attrs.get("missing", [])
    return table, per_run


COMPARISON = "compare60k"
"""The round that compares the algorithms at the chosen settings (equal transitions; results/tuning/README.md)."""


def learning_curves(per_config: list[str] | None = None, bin_steps: int = 2000, out: Path | None = None,
                    rounds: list[str] | None = None, title: str | None = None, interim: bool = False) -> Path:
    """Distance per episode and the off-road share against training transitions, mean over seeds, per config
    (of ``rounds`` only, where given)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = recorded_runs(interim)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for (rnd, cfg), g in runs.groupby(["round", "config"], sort=False):
        if (per_config and cfg not in per_config) or (rounds and rnd not in rounds):
            continue
        curves = []
        for _, r in g.iterrows():
            ep = pd.read_csv(RUNS / r["run"] / "episodes.csv")
            b = (ep["end_step"] // bin_steps) * bin_steps + bin_steps / 2
            curves.append(pd.DataFrame({"distance": ep.groupby(b)["distance"].mean(),
                                        "off_road": ep.groupby(b)["termination"].apply(lambda t: (t == "off_road").mean()),
                                        "cost": ep.groupby(b)["c_coll"].mean()}))
        c = pd.concat(curves).groupby(level=0).mean()
        label = f"{rnd}/{cfg} ({len(g)} seeds)"
        axes[0].plot(c.index, c["distance"], label=label)
        axes[1].plot(c.index, c["off_road"], label=label)
        axes[2].plot(c.index, c["cost"], label=label)
    axes[0].set(xlabel="transitions", ylabel="distance per episode (m)", title="Progress (with exploration noise)")
    axes[1].set(xlabel="transitions", ylabel="share of episodes ending off the road", title="Off-road endings", ylim=(0, 1))
    axes[2].set(xlabel="transitions", ylabel="collision cost per episode (v^2, m^2/s^2)", title="Cost (safe-RL convention)")
    axes[0].legend(fontsize=7)
    fig.suptitle(title or f"Tuning runs: baseline only, seeds >= {MIN_SEED}; every recorded run (mean over seeds, bins of {bin_steps})")
    out = out or TUNING / "learning_curves.png"
    artifacts.write_figure(fig, out)
    return out


def write_summary(interim: bool = False) -> pd.DataFrame:
    """``summary.{csv,md}``, ``per_run.csv`` and the figures; ``interim`` (runs the index names not recorded yet):
    the summary's Markdown says so first, naming them."""
    table, per_run = summary(interim)
    artifacts.write_table(table, TUNING, "summary")
    if table.attrs.get("missing"):
        md = TUNING / "summary.md"
        with artifacts.atomic_path(md) as tmp:
            tmp.write_text(f"**INTERIM**: {len(table.attrs['missing'])} run(s) of the index have no record yet and are "
                           f"left out: {', '.join(table.attrs['missing'])}.\n\n" + md.read_text())
    with artifacts.atomic_path(TUNING / "per_run.csv") as tmp:
        per_run.to_csv(tmp, index=False, float_format=artifacts.CSV_FLOAT)
    learning_curves(interim=interim)
    constrained = table.loc[table["rule"] == 3, "round"].unique()
    runs = recorded_runs(interim) if len(constrained) else None  # verified once, not once per round
    for rnd in constrained:
        constraint.curves(runs[runs["round"] == rnd], RUNS, rnd, TUNING / f"{rnd}.png")
        if (table.loc[table["round"] == rnd, "seeds"] >= 3).any():
            print(constraint.report(table, per_run, rnd, TUNING / f"{rnd}.md"))
    if (table["round"] == COMPARISON).any():
        learning_curves(rounds=[COMPARISON], out=TUNING / f"{COMPARISON}.png", interim=interim,
                        title=f"DDPG, TD3 and SAC at the chosen settings ({COMPARISON}: equal transitions, the same "
                              f"seeds; mean over seeds, bins of 2000)")
    return table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m uarl.procedures.tuning", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="train a round's runs without a record")
    r.add_argument("round")
    r.add_argument("--workers", type=int, default=0)
    sm = sub.add_parser("summary", help="results/tuning/summary.{csv,md} and learning_curves.png")
    sm.add_argument("--interim", action="store_true",
                    help="leave out the index's runs that have no record yet (a round in progress), saying so")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "run":
            run_round(args.round, args.workers)
        table = write_summary(getattr(args, "interim", False))
        with pd.option_context("display.width", 200, "display.max_columns", 40):
            print(table.to_string(index=False))
    except USER_ERRORS as e:
        return failed(e)
    return 0



def evaluation_sources(interim: bool = False) -> list[tuple[str, Path]]:
    """(label, record folder) of every recorded tuning run with an evaluation, labelled
    ``tuning <config> (<algo>)``: a configuration's runs pool across rounds (a confirmation round
    adds seeds) where every parameter but the seed is the same; a name that several rounds give to other
    parameters (or upstream artifacts) is ``tuning <round>/<config>``, ``<round>`` the first round of those (so a
    confirmation's seeds still pool with the round it confirms). A run
    that several rounds name (a reference kept in a later round) appears once. A run the index names without a
    verified record is an error (``recorded_runs``; ``interim``: left out)."""
    runs = recorded_runs(interim)
    found, seen = [], set()
    for _, r in runs.iterrows():
        d = RUNS / r["run"]
        if r["run"] in seen:  # a later round's reference to an earlier run: the same record, counted once
            continue
        seen.add(r["run"])
        if (d / "evaluation.csv").exists():
            man = artifacts.read_json(d / "manifest.json")
            params = man["params"]
            # what makes the policy but its seed: the parameters and the upstream artifacts it read (a perception
            # network of another affordance set is another configuration under the same name)
            found.append((r["round"], r["config"], params["ddpg"].get("name", "ddpg"),
                          artifacts.digest({"params": {k: v for k, v in params.items() if k != "seed"},
                                            "inputs": man.get("inputs", {})}), d,
                          not encoders.get(params["ddpg"].get("encoder", encoders.DEFAULT)).study_agent))
    return list(zip(source_labels(found), [f[4] for f in found]))


def source_labels(found: list[tuple]) -> list[str]:
    """The label of each (round, config, algo, identity, folder, privileged) of ``evaluation_sources``, in order."""
    kinds, first = {}, {}
    for rnd, config, _, ident, _, _ in found:
        kinds.setdefault(config, set()).add(ident)
        first.setdefault((config, ident), rnd)
    # the simulator's own affordances: the upper bound of perception, a reference no study condition may use
    return [("reference, privileged state: " if privileged else "tuning ")
            + (f"{config} ({algo})" if len(kinds[config]) == 1 else f"{first[config, ident]}/{config} ({algo})")
            for rnd, config, algo, ident, _, privileged in found]


CHOSEN = TUNING / "chosen.yaml"
"""The configuration the tuning chose (``RULE.md`` applied by ``winner``), written after the last round;
``params/paper.yaml`` (the second edition) uses it."""


TIE = 0.05
"""Scores within this of the best count as tied (``RULE.md``)."""


def winner(table: pd.DataFrame, round_name: str) -> dict:
    """``RULE.md`` applied to one round of ``summary()``: among configurations with >= 3 seeds, the
    highest score; within ``TIE`` of it, in turn: meets the goal, the lower worst training-map
    off-road rate, DDPG, the lower CPU cost. Returns the winning row (a dict) with ``tied`` (the others)."""
    study_agents = table.get("encoder", pd.Series(encoders.DEFAULT, index=table.index)).fillna(encoders.DEFAULT).map(
        lambda e: encoders.get(e).study_agent)
    t = table[(table["round"] == round_name) & (table["seeds"] >= 3) & study_agents].copy()
    if t.empty:
        raise ValueError(f"round {round_name!r}: no configuration with at least 3 recorded seeds")
    best = t["score"].max()
    tied = t[t["score"] >= best - TIE].copy()
    tied["_goal"] = ~tied.get("meets_goal", pd.Series(False, index=tied.index)).fillna(False).astype(bool)
    tied["_off"] = tied.get("train_off_road_rate_max", pd.Series(np.nan, index=tied.index)).fillna(1.0)
    tied["_ddpg"] = tied["algo"] != "ddpg"
    tied = tied.sort_values(["_goal", "_off", "_ddpg", "cpu_ms_per_transition"], kind="stable")
    row = tied.iloc[0].drop(labels=["_goal", "_off", "_ddpg"]).to_dict()
    row["tied"] = [c for c in tied["config"] if c != row["config"]]
    return row


if __name__ == "__main__":
    sys.exit(main())
