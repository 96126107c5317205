"""The deployment gates (``uarl.rl.gate``) on a tuning configuration's final policies: no training.

    python -m uarl.procedures.deployment ROUND CONFIG    # results/tuning/gate/<round>_<config>.{csv,md,png}
"""

from __future__ import annotations

import argparse
import sys

import pandas as pd

from uarl import artifacts
from uarl.procedures import tuning
from uarl.risk.estimators import RiskContext
from uarl.rl import algos
from uarl.rl import train as rl
from uarl.rl.competence import AgentPolicy
from uarl.rl.gate import Signal, plot, sweep
from uarl.stages import Stages


def tuning_policies(round_name: str, config_name: str, seeds=None):
    """(run name, competence.AgentPolicy) of a tuning configuration's runs: each final policy from its record's
    ``policy.pt``, else from this machine's build (``final_model.zip``)."""
    out = []
    for name, spec in tuning.specs_of(tuning.load_round(round_name), require_clean=False):
        if name != config_name or (seeds is not None and spec.seed not in seeds):
            continue
        record = tuning.RUNS / spec.artifact.dir.name
        encoder = rl.make_encoder(spec)
        if (record / rl.POLICY).exists():
            model = rl.load_policy(spec, record / rl.POLICY)
        elif (spec.artifact.dir / "final_model.zip").exists():
            model = algos.get(spec.algo).load(spec.artifact.dir / "final_model.zip", device="cpu")
        else:
            raise FileNotFoundError(f"{spec.artifact.dir.name}: neither {record / rl.POLICY} nor a final model in "
                                    f"{spec.artifact.dir}: its final policy cannot be rebuilt without re-training it")
        a = spec.study.algo
        out.append((spec.artifact.dir.name, AgentPolicy(model, f"{config_name} seed {spec.seed}", encoder, a.previous_action,
                                                        a.encoder, a.history), spec))
    if not out:
        raise ValueError(f"round {round_name!r} has no configuration {config_name!r}")
    return out


def main(argv=None) -> int:
    """``python -m uarl.procedures.deployment ROUND CONFIG``: every gate on that tuning configuration's final policies, into
    ``results/tuning/gate/<round>_<config>.{csv,md,png}``."""
    ap = argparse.ArgumentParser(prog="python -m uarl.procedures.deployment", description=__doc__.split("\n")[0])
    ap.add_argument("round")
    ap.add_argument("config")
    ap.add_argument("--shares", default="0.05,0.1,0.2")
    ap.add_argument("--episodes-per-map", type=int, default=10)
    ap.add_argument("--il-profile", default="paper", help="whose IL networks give the MC-dropout signal")
    ap.add_argument("--seeds", default=None, help="only these seeds' policies, e.g. 100,101")
    args = ap.parse_args(argv)
    try:
        artifacts.require_committed("results/tuning/gate")
        shares = [float(x) for x in args.shares.split(",")]
        if args.episodes_per_map < 1:
            raise ValueError(f"--episodes-per-map={args.episodes_per_map}: give at least 1")
        policies = tuning_policies(args.round, args.config,
                                   None if args.seeds is None else [int(x) for x in args.seeds.split(",")])
        il = Stages(args.il_profile).il
        ctx = RiskContext(il_dir=il.dir, seed=0, device="cpu")
        rows = []
        for run, policy, spec in policies:
            signals = {n: Signal(n, ctx, seed=spec.seed) for n in ("speed", "mc_dropout", "oracle")}
            s = spec.study
            maps = list(dict.fromkeys([*s.env.train_maps, s.env.heldout_map]))
            t = sweep(policy, signals, shares, maps, args.episodes_per_map, s.env.image_size, s.env.env_kwargs(s.run.duration))
            rows.append(t.assign(policy=policy.name, run=run))
        table = pd.concat(rows, ignore_index=True)
        out = tuning.TUNING / "gate"
        out.mkdir(parents=True, exist_ok=True)
        artifacts.write_table(table, out, f"{args.round}_{args.config}")
        plot(table, out / f"{args.round}_{args.config}.png",
             title=f"Deployment gates on {args.config}'s final policies\n({args.round}; {len(policies)} seeds x "
                   f"{args.episodes_per_map} episodes per map)")
        artifacts.write_json(out / f"{args.round}_{args.config}.json", artifacts.manifest(
            "deployment_gate", {"round": args.round, "config": args.config, "shares": sorted(shares),
                                "episodes_per_map": args.episodes_per_map, "il_profile": args.il_profile,
                                "il_key": il.key, "seeds": sorted(int(s.seed) for _, _, s in policies)}, None,
            runs=sorted(r for r, _, _ in policies)))
        print(table.to_string(index=False))
    except (ValueError, FileNotFoundError, artifacts.ArtifactError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
