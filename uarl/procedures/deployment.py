"""The deployment gates (``uarl.rl.gate``) on a tuning configuration's final policies: no training.

    python -m uarl.procedures.deployment ROUND[,ROUND] CONFIG [--workers 2]
        # results/tuning/gate/<round>[+<round>]_<config>.{csv,md,png,json} and <name>_pooled.{csv,md}, <name>_vs_speed.{csv,md}

The configuration's runs in every round named (e.g. a round and its confirmation: more seeds of one
configuration) each drive the fixed evaluation episodes once ungated and once per (signal, share) gated. Written:
one row per (policy, signal, share); the rows pooled over the policies; each signal against the speed gate at the
same share, paired by policy (mean difference with its t-interval); the figure; the manifest.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
from datetime import datetime, timezone

import pandas as pd
from tqdm.auto import tqdm

from uarl import artifacts
from uarl.plumbing import die_with_parent
from uarl.procedures import tuning
from uarl.risk.estimators import REGISTRY, RiskContext
from uarl.rl import algos
from uarl.rl import train as rl
from uarl.rl.competence import AgentPolicy
from uarl.rl.gate import SIGNALS, Signal, plot, pooled, sweep, versus_speed
from uarl.stages import Stages


def tuning_specs(rounds, config_name: str, seeds=None) -> list:
    """(run name, RunSpec) of a configuration's runs in each of ``rounds`` (a round name or a list), in round order,
    each run once (a round that repeats another's run shares its record)."""
    out, seen = [], set()
    for round_name in [rounds] if isinstance(rounds, str) else list(rounds):
        found = False
        for name, spec in tuning.specs_of(tuning.load_round(round_name), require_clean=False):
            if name != config_name:
                continue
            found = True
            if (seeds is None or spec.seed in seeds) and spec.artifact.dir.name not in seen:
                seen.add(spec.artifact.dir.name)
                out.append((spec.artifact.dir.name, spec))
        if not found:
            raise ValueError(f"round {round_name!r} has no configuration {config_name!r}")
    if not out:
        raise ValueError(f"rounds {rounds!r}: no run of {config_name!r} at seeds {seeds}")
    return out


def policy_of(spec, config_name: str) -> AgentPolicy:
    """The run's final policy: from its record's ``policy.pt``, else from this machine's build (``final_model.zip``)."""
    record = tuning.RUNS / spec.artifact.dir.name
    if (record / rl.POLICY).exists():
        model = rl.load_policy(spec, record / rl.POLICY)
    elif (spec.artifact.dir / "final_model.zip").exists():
        model = algos.get(spec.algo).load(spec.artifact.dir / "final_model.zip", device="cpu")
    else:
        raise FileNotFoundError(f"{spec.artifact.dir.name}: neither {record / rl.POLICY} nor a final model in "
                                f"{spec.artifact.dir}: its final policy cannot be rebuilt without re-training it")
    a = spec.study.algo
    return AgentPolicy(model, f"{config_name} seed {spec.seed}", rl.make_encoder(spec), a.previous_action, a.encoder,
                       a.history)


def tuning_policies(rounds, config_name: str, seeds=None):
    """(run name, competence.AgentPolicy, RunSpec) of a configuration's runs (``tuning_specs``)."""
    return [(run, policy_of(spec, config_name), spec) for run, spec in tuning_specs(rounds, config_name, seeds)]


def signal_context(il_profile: str, signals) -> RiskContext:
    """What the signals read: the IL networks of ``il_profile`` and, where a signal's estimator needs it (its
    registry's ``needs``: ``mahalanobis``'s Gaussian of the IL training states), their dataset, checked here before
    any drive."""
    stages = Stages(il_profile)
    data = None
    wants = [n for n in signals if SIGNALS[n] is not None and "dataset" in REGISTRY[n].needs]
    if wants:
        data = stages.dataset
        if not data.is_valid():
            raise FileNotFoundError(f"--signals: {', '.join(wants)} read(s) the IL training states, and profile "
                                    f"{il_profile!r} has no dataset here ({data.dir}): run `python -m uarl.notebook "
                                    f"01_data --profile {il_profile}` first, or leave {', '.join(wants)} out of --signals")
    return RiskContext(il_dir=stages.il.dir, dataset_dir=None if data is None else data.dir, seed=0, device="cpu")


def gate_one(job) -> pd.DataFrame:
    """One final policy's sweep (a worker's job): its signals seeded by the run's seed, one torch thread."""
    import torch

    run, spec, config_name, signal_names, ctx, shares, episodes_per_map, progress = job
    torch.set_num_threads(1)
    policy = policy_of(spec, config_name)
    signals = {n: Signal(n, ctx, seed=spec.seed) for n in signal_names}
    s = spec.study
    maps = list(dict.fromkeys([*s.env.train_maps, s.env.heldout_map]))
    t = sweep(policy, signals, shares, maps, episodes_per_map, s.env.image_size, s.env.env_kwargs(s.run.duration),
              progress=progress)
    return t.assign(policy=policy.name, run=run)


def replotted(out, name: str, rounds: list, config_name: str) -> tuple[pd.DataFrame, dict]:
    """The committed table ``<name>.csv`` of these rounds and configuration and its manifest, which gains
    ``replotted`` (this commit and time: the derived tables and the figure; the drives stay the manifest's own)."""
    path = out / f"{name}.json"
    if not path.exists():
        raise FileNotFoundError(f"--replot: no {path}: drive the gates first (without --replot)")
    man = artifacts.read_json(path)
    if man["params"].get("rounds", [man["params"].get("round")]) != rounds or man["params"]["config"] != config_name:
        raise ValueError(f"--replot: {path} is of rounds {man['params'].get('rounds')} and config "
                         f"{man['params']['config']!r}, not {rounds} and {config_name!r}")
    table = pd.read_csv(out / f"{name}.csv", index_col=0)
    sha = artifacts.sha256_file(out / f"{name}.csv")
    if man.setdefault("table_sha256", sha) != sha:
        raise ValueError(f"--replot: {out / f'{name}.csv'} is not the table its manifest {path} records")
    man["replotted"] = {"git_commit": artifacts.git_commit(),
                        "created": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    return table, man


def main(argv=None) -> int:
    """``python -m uarl.procedures.deployment ROUND[,ROUND] CONFIG``: every gate on that tuning configuration's final
    policies, into ``results/tuning/gate/``."""
    ap = argparse.ArgumentParser(prog="python -m uarl.procedures.deployment", description=__doc__.split("\n")[0])
    ap.add_argument("round", help="a round, or several joined by commas (e.g. a round and its confirmation)")
    ap.add_argument("config")
    ap.add_argument("--shares", default="0.05,0.1,0.2")
    ap.add_argument("--episodes-per-map", type=int, default=10)
    ap.add_argument("--signals", default=",".join(SIGNALS), help=f"some of {list(SIGNALS)} (speed, the placebo, always)")
    ap.add_argument("--il-profile", default="paper", help="whose IL networks give the MC-dropout and Mahalanobis signals")
    ap.add_argument("--seeds", default=None, help="only these seeds' policies, e.g. 100,101")
    ap.add_argument("--workers", type=int, default=1, help="policies driven at once (one process and torch thread each)")
    ap.add_argument("--replot", action="store_true",
                    help="no drives: the pooled and paired tables and the figure again from the committed table")
    args = ap.parse_args(argv)
    try:
        artifacts.require_committed("results/tuning/gate")
        shares = [float(x) for x in args.shares.split(",")]
        if args.episodes_per_map < 1:
            raise ValueError(f"--episodes-per-map={args.episodes_per_map}: give at least 1")
        if args.workers < 1:
            raise ValueError(f"--workers={args.workers}: give at least 1")
        names = list(dict.fromkeys(["speed", *[x for x in args.signals.split(",") if x]]))
        if set(names) - set(SIGNALS):
            raise ValueError(f"--signals={args.signals!r}: allowed {list(SIGNALS)}")
        if not shares or min(shares) <= 0 or max(shares) >= 1:
            raise ValueError(f"--shares={args.shares!r}: give shares of states in (0, 1) for the gates to fire on")
        rounds = [r for r in args.round.split(",") if r]
        name = f"{'+'.join(rounds)}_{args.config}"
        out = tuning.TUNING / "gate"
        if args.replot:
            table, man = replotted(out, name, rounds, args.config)
            specs = [(r, None) for r in man["runs"]]
            episodes_per_map = man["params"]["episodes_per_map"]
        else:
            specs = tuning_specs(rounds, args.config,
                                 None if args.seeds is None else [int(x) for x in args.seeds.split(",")])
            for _, spec in specs:  # every policy rebuilds here, before any drive
                policy_of(spec, args.config)
            ctx = signal_context(args.il_profile, names)
            jobs = [(run, spec, args.config, names, ctx, shares, args.episodes_per_map, args.workers == 1)
                    for run, spec in specs]
            if args.workers == 1:
                tables = [gate_one(j) for j in jobs]
            else:
                with mp.get_context("spawn").Pool(min(args.workers, len(jobs)), initializer=die_with_parent) as pool:
                    tables = list(tqdm(pool.imap(gate_one, jobs), total=len(jobs), desc="deployment gates", unit="policy"))
            table = pd.concat(tables, ignore_index=True)
            episodes_per_map = args.episodes_per_map
            out.mkdir(parents=True, exist_ok=True)
            artifacts.write_table(table, out, name)
            man = artifacts.manifest(
                "deployment_gate", {"rounds": rounds, "config": args.config, "shares": sorted(shares), "signals": names,
                                    "signal_params": {n: SIGNALS[n] for n in names},
                                    "episodes_per_map": args.episodes_per_map, "il_profile": args.il_profile,
                                    "il_key": Stages(args.il_profile).il.key,
                                    "dataset_key": None if ctx.dataset_dir is None else Stages(args.il_profile).dataset.key,
                                    "seeds": sorted(int(s.seed) for _, s in specs)}, None,
                runs=sorted(r for r, _ in specs), table_sha256=artifacts.sha256_file(out / f"{name}.csv"))
        artifacts.write_table(pooled(table), out, f"{name}_pooled")
        artifacts.write_table(versus_speed(table), out, f"{name}_vs_speed")
        plot(table, out / f"{name}.png",
             title=f"Deployment gates on {args.config}'s final policies ({', '.join(rounds)}: {len(specs)} seeds x "
                   f"{episodes_per_map} episodes per map)")
        artifacts.write_json(out / f"{name}.json", man)
        print(pooled(table).to_string(index=False))
    except (ValueError, FileNotFoundError, artifacts.ArtifactError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
