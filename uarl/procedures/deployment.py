"""The deployment gates (``uarl.procedures.gate``) on a tuning configuration's final policies: no training.

    python -m uarl.procedures.deployment ROUND[,ROUND] CONFIG [--workers 2]
        # results/tuning/gate/<round>[+<round>]_<config>.{csv,md,png,json} and <name>_pooled.{csv,md}, <name>_vs_speed.{csv,md}

The configuration's runs in every round named (e.g. a round and its confirmation: more seeds of one
configuration) each drive the fixed evaluation episodes once ungated and once per (signal, share) gated. Written:
one row per (policy, signal, share); the rows pooled over the policies; each signal against the speed gate at the
same share, paired by policy (mean difference with its t-interval); the figure; the manifest.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import sys
from datetime import datetime, timezone

import pandas as pd
from tqdm.auto import tqdm

from uarl import artifacts, records
from uarl.plumbing import die_with_parent
from uarl.procedures import USER_ERRORS, failed
from uarl.procedures import tuning
from uarl.risk.estimators import REGISTRY, RiskContext
from uarl.rl import algos
from uarl.rl import train as rl
from uarl.rl.competence import AgentPolicy
from uarl.procedures.gate import SIGNALS, Signal, plot, pooled, sweep, versus_speed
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
            names = [c["name"] for c in tuning.load_round(round_name)["configs"]]
            raise ValueError(f"round {round_name!r} has no configuration {config_name!r}; its configurations: {names}")
    if not out:
        raise ValueError(f"rounds {rounds!r}: no run of {config_name!r} at seeds {seeds}")
    return out


def final_policy_file(spec, record=None):
    """Where the run's final policy is: its record's ``policy.pt``, its build folder's, or the build's
    ``final_model.zip``; None where it cannot be rebuilt without re-training."""
    for f in ([] if record is None else [record / rl.POLICY]) + [spec.artifact.dir / rl.POLICY,
                                                                  spec.artifact.dir / "final_model.zip"]:
        if f.exists():
            return f
    return None


def policy_of(spec, config_name: str, record=None) -> AgentPolicy:
    """The run's final policy (``final_policy_file``; a tuning run's record by default)."""
    record = tuning.RUNS / spec.artifact.dir.name if record is None else record
    f = final_policy_file(spec, record)
    if f is None:
        raise FileNotFoundError(f"{spec.artifact.dir.name}: neither {record / rl.POLICY} nor a final policy in "
                                f"{spec.artifact.dir}: its final policy cannot be rebuilt without re-training it")
    # verified before it drives: a changed byte in a record's (or a build's) files is an error naming it
    records.verify(record, spec.artifact.key) if f.parent == record else spec.artifact.manifest()
    model = rl.load_policy(spec, f) if f.name == rl.POLICY else algos.get(spec.algo).load(f, device="cpu")
    a = spec.study.algo
    return AgentPolicy(model, f"{config_name} seed {spec.seed}", rl.make_encoder(spec), a.previous_action, a.encoder,
                       a.history, spec.study.perception.affordances)


def tuning_policies(rounds, config_name: str, seeds=None):
    """(run name, competence.AgentPolicy, RunSpec) of a configuration's runs (``tuning_specs``)."""
    return [(run, policy_of(spec, config_name), spec) for run, spec in tuning_specs(rounds, config_name, seeds)]


def signal_context(il_profile, signals) -> RiskContext:
    """What the signals read: the IL networks of ``il_profile`` (a profile name or a ``Stages``) and, where a
    signal's estimator needs it (its registry's ``needs``: ``mahalanobis``'s Gaussian of the IL training states),
    their dataset, checked here before any drive."""
    stages = Stages(il_profile) if isinstance(il_profile, str) else il_profile
    data = None
    wants = needing_dataset(signals)
    if wants:
        data = stages.dataset
        if not data.is_valid():
            raise FileNotFoundError(f"--signals: {', '.join(wants)} read(s) the IL training states, and profile "
                                    f"{stages.P.profile!r} has no dataset here ({data.dir}): run `python -m uarl.notebook "
                                    f"01_data --profile {stages.P.profile}` first, or leave {', '.join(wants)} out of --signals")
    return RiskContext(il_dir=stages.il.dir, dataset_dir=None if data is None else data.dir, seed=0, device="cpu")


def needing_dataset(signals) -> list[str]:
    """The signals whose estimator reads the IL dataset (its registry's ``needs``)."""
    return [n for n in signals if SIGNALS[n] is not None and "dataset" in REGISTRY[n].needs]


def study_gate(S, runs, progress: bool = True):
    """The gates (``S.study.gate``) on a study's final policies (``Stages`` ``S``; 08): those of ``runs`` (its
    finished runs) whose final policy can be rebuilt here (``final_policy_file``: the record's or the build's), in
    order, at most ``gate.max_policies``; every signal whose inputs are here (``mahalanobis`` where the dataset
    is). None where no final policy is."""
    g, study = S.study.gate, S.study
    found = [(r, records.source(r)) for r in runs]
    found = [(r, d) for r, d in found if d is not None and final_policy_file(r, d) is not None][:g.max_policies]
    if not found:
        return None
    data_here = S.dataset.is_valid()
    names = [n for n in SIGNALS if data_here or not needing_dataset([n])]
    ctx = signal_context(S, names)
    episodes = g.episodes_per_map or study.run.eval_episodes_per_map or study.competence.episodes_per_map
    tables = [gate_one((r.artifact.dir.name, r, r.condition.name, names, ctx, list(g.shares), episodes, progress, d))
              for r, d in found]
    return pd.concat(tables, ignore_index=True)


def write(table: pd.DataFrame, out, name: str, title: str) -> None:
    """``<name>.{csv,md}`` and what ``derived`` writes, into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    artifacts.write_table(table, out, name)
    derived(table, out, name, title)


def derived(table: pd.DataFrame, out, name: str, title: str) -> None:
    """``<name>_pooled.{csv,md}``, ``<name>_vs_speed.{csv,md}`` and ``<name>.png`` of a gate table, into ``out``."""
    artifacts.write_table(pooled(table), out, f"{name}_pooled")
    artifacts.write_table(versus_speed(table), out, f"{name}_vs_speed")
    plot(table, out / f"{name}.png", title=title)


def gate_one(job) -> pd.DataFrame:
    """One final policy's sweep (a worker's job): its signals seeded by the run's seed, one torch thread."""
    import torch

    run, spec, config_name, signal_names, ctx, shares, episodes_per_map, progress, record = job
    torch.set_num_threads(1)
    policy = policy_of(spec, config_name, record)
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
    if not (out / f"{name}.csv").exists():
        raise FileNotFoundError(f"--replot: no {out / f'{name}.csv'} (its manifest {path} is there): drive the gates again")
    sha = artifacts.sha256_file(out / f"{name}.csv")
    if man.setdefault("table_sha256", sha) != sha:  # a manifest from before the hash was kept adopts the table's
        raise ValueError(f"--replot: {out / f'{name}.csv'} is not the table its manifest {path} records (changed or "
                         "emptied): drive the gates again")
    table = pd.read_csv(out / f"{name}.csv", index_col=0)
    man["replotted"] = {"git_commit": artifacts.git_commit(),
                        "created": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    return table, man


def title_of(config_name: str, rounds: list, policies: int, episodes_per_map: int) -> str:
    return (f"Deployment gates on {config_name}'s final policies ({', '.join(rounds)}: {policies} seeds x "
            f"{episodes_per_map} episodes per map)")


def numbers(option: str, text: str, kind=float) -> list:
    """A comma-separated option's values (``kind``: float or int), or an error naming the option and the bad value."""
    out = []
    for x in (t.strip() for t in str(text).split(",")):
        try:
            v = kind(x)
        except ValueError:
            raise ValueError(f"{option}={text!r}: {x!r} is not {'an integer' if kind is int else 'a number'}; "
                             f"give {'integers' if kind is int else 'numbers'} joined by commas") from None
        if kind is float and not math.isfinite(v):
            raise ValueError(f"{option}={text!r}: {x!r} is not a finite number")
        out.append(v)
    return out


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
        shares = numbers("--shares", args.shares)
        seeds = None if args.seeds is None else numbers("--seeds", args.seeds, int)
        if args.episodes_per_map < 1:
            raise ValueError(f"--episodes-per-map={args.episodes_per_map}: give at least 1")
        if args.workers < 1:
            raise ValueError(f"--workers={args.workers}: give at least 1")
        names = list(dict.fromkeys(["speed", *[x for x in args.signals.split(",") if x]]))
        if set(names) - set(SIGNALS):
            raise ValueError(f"--signals={args.signals!r}: allowed {list(SIGNALS)}")
        if not shares or min(shares) <= 0 or max(shares) >= 1:
            raise ValueError(f"--shares={args.shares!r}: give shares of states in (0, 1) for the gates to fire on")
        commit = artifacts.require_committed("results/tuning/gate")  # the options first: bad input fails before this
        rounds = [r for r in args.round.split(",") if r]
        name = f"{'+'.join(rounds)}_{args.config}"
        out = tuning.TUNING / "gate"
        if args.replot:
            table, man = replotted(out, name, rounds, args.config)
            derived(table, out, name, title_of(args.config, rounds, len(man["runs"]), man["params"]["episodes_per_map"]))
        else:
            specs = tuning_specs(rounds, args.config, seeds)
            for _, spec in specs:  # every policy rebuilds here, before any drive
                policy_of(spec, args.config)
            stages = Stages(args.il_profile)
            ctx = signal_context(stages, names)
            jobs = [(run, spec, args.config, names, ctx, shares, args.episodes_per_map, args.workers == 1, None)
                    for run, spec in specs]
            if args.workers == 1:
                tables = [gate_one(j) for j in jobs]
            else:
                with mp.get_context("spawn").Pool(min(args.workers, len(jobs)), initializer=die_with_parent) as pool:
                    tables = list(tqdm(pool.imap(gate_one, jobs), total=len(jobs), desc="deployment gates", unit="policy"))
            table = pd.concat(tables, ignore_index=True)
            write(table, out, name, title_of(args.config, rounds, len(specs), args.episodes_per_map))
            man = artifacts.manifest(
                "deployment_gate", {"rounds": rounds, "config": args.config, "shares": sorted(shares), "signals": names,
                                    "signal_params": {n: SIGNALS[n] for n in names},
                                    "episodes_per_map": args.episodes_per_map, "il_profile": args.il_profile,
                                    "il_key": stages.il.key,
                                    "dataset_key": None if ctx.dataset_dir is None else stages.dataset.key,
                                    "seeds": sorted(int(s.seed) for _, s in specs)}, None,
                runs=sorted(r for r, _ in specs), table_sha256=artifacts.sha256_file(out / f"{name}.csv"), git_commit=commit)
        artifacts.write_json(out / f"{name}.json", man)
        print(pooled(table).to_string(index=False))
    except USER_ERRORS as e:
        return failed(e)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
