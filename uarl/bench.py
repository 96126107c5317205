"""Speed benchmarks, printed as figures (never asserted in tests: machines are shared).

    python -m uarl.bench            # everything
    python -m uarl.bench sim data   # some sections
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from uarl import artifacts, config
from uarl.imitation import MC_N, MC_P
from uarl.plumbing import device
from uarl.procedures import tuning
from uarl.rl import train as rl


def _rate(n: int, seconds: float) -> float:
    return n / seconds if seconds > 0 else float("nan")


def bench_sim(steps: int = 1500) -> dict:
    from uarl.scenario.expert import IDMExpert
    from uarl.scenario.sim import make_env

    print("== scenario (uarl/Town-v0, 64x64 camera, one process) ==")
    res = {}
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
            rate = _rate(steps, time.perf_counter() - t)
            res[f"sim_{map_name}_{'expert' if label == 'IDM expert' else 'fixed'}_steps_per_s"] = rate
            print(f"  {map_name:6s} {label:12s} {rate:7.1f} steps/s (goal >= 200)")
    res.update(bench_search_shortcuts())
    return res


def bench_search_shortcuts(steps: int = 400, reps: int = 3) -> dict:
    """CPU ms per simulator step (physics and camera, the IDM expert driving) with highway-env's own lane
    and neighbour searches against the exact pruned ones (``uarl.scenario.fastroad``), interleaved, the
    profile paper's traffic, every map."""
    from uarl.scenario.expert import IDMExpert
    from uarl.scenario.sim import make_env

    s = config.load("paper")
    kw = s.env.env_kwargs(s.run.duration)
    ms: dict[str, list[float]] = {"highway_env": [], "shortcuts": []}
    for rep in range(reps):
        for label, on in (("highway_env", False), ("shortcuts", True)):
            total = 0.0
            for map_name in ("track", "large", "oval"):
                env, expert = make_env(map_name, s.env.image_size, exact_search_shortcuts=on, **kw), IDMExpert()
                env.reset(seed=rep)
                t = time.thread_time()
                for _ in range(steps):
                    _, _, term, trunc, _ = env.step(expert(env))
                    if term or trunc:
                        env.reset()
                total += time.thread_time() - t
            ms[label].append(1000 * total / (3 * steps))
    ratio = float(np.median(np.array(ms["highway_env"]) / np.array(ms["shortcuts"])))
    print(f"  simulator step (expert, 3 maps): highway-env's searches {np.median(ms['highway_env']):.2f} ms, "
          f"pruned {np.median(ms['shortcuts']):.2f} ms: {ratio:.2f}x (bit-identical)")
    return {"sim_ms_per_step": {k: [round(x, 3) for x in v] for k, v in ms.items()}, "sim_search_shortcuts_speedup": ratio}


def bench_data(episodes_per_map: int = 4, profile: str = "paper") -> dict:
    """Expert samples per second, one process against one per core (the profile's scenario)."""
    from uarl.scenario.data import CollectConfig, collect

    cores = os.cpu_count() or 1
    base = CollectConfig.of(config.load(profile))
    print(f"== expert collection ({episodes_per_map} episodes per map, {len(base.maps)} maps, profile {profile}) ==")
    rates = {}
    for workers in sorted({1, cores}):
        cfg = replace(base, episodes_per_map=episodes_per_map, workers=workers)
        t = time.perf_counter()
        n = len(collect(cfg, progress=False))
        rates[workers] = _rate(n, time.perf_counter() - t)
        print(f"  workers={workers}: {rates[workers]:7.1f} samples/s ({n} samples)")
    res = {"data_samples_per_s": rates[1]}
    if cores > 1:
        print(f"  parallel / single = {rates[cores] / rates[1]:.2f}x on {cores} cores (goal >= 1.7x on 2)")
        res["data_parallel_over_single"] = rates[cores] / rates[1]
    return res


def bench_mc(states: int = 64, width: int = 32) -> None:
    import torch

    from uarl.imitation.model import ResNet18Dropout
    from uarl.imitation.uncertainty import MCConfig, mc_predict, mc_predict_loop

    torch.manual_seed(0)
    model = ResNet18Dropout(0.3, width=width).eval()
    images = (torch.rand(states, 3, 64, 64) * 255).to(torch.uint8).numpy()
    print(f"== MC dropout ({states} states, ResNet18-dropout width {width}, {torch.get_num_threads()} threads) ==")
    res = {}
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
        res[f"mc_batched_over_loop_N{N}"] = batched / loop
    res["mc_batched_over_loop"] = res["mc_batched_over_loop_N20"]
    return res


REFERENCE = {"algo": {"encoder": "cnn", "actor_warmup": 0, "preact_l2": 0.0}, "run": {"risk_every": 1}}
"""The configuration the project had before the frozen encoder (end-to-end CNN, plain SB3 update, Var every step)."""


def default_numerics() -> dict:
    """The defaults of ``uarl.config`` for every option the second edition pins (``EDITION2_NUMERICS``):
    since the fast path became the default: the frozen encoder compiled and in bf16, the environments' risk forwards batched."""
    d = config.Study()
    return {sec: {f: getattr(getattr(d, sec), f) for f in fields} for sec, fields in config.EDITION2_NUMERICS.items()
            if sec in ("algo", "run")}


def default_estimator(p: float, N: int) -> dict:
    """The default aware condition's estimator (``config.Study().conditions``) at the profile's p and N."""
    risk = next(c.risk for c in config.Study().conditions if c.risk is not None)
    return {"estimator": risk.estimator, "params": {**risk.params, "p": p, "N": N}}


REFERENCE_AWARE = {"name": "aware", "l_risk": 0.02, "risk": {"estimator": "mc_dropout", "params": {"p": MC_P, "N": MC_N}}}


def _merge(a: dict, b: dict) -> dict:
    out = {**a}
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def bench_rl(steps: int = 300, warmup: int = 200, reps: int = 3, width: int = 32, profile: str = "paper",
             first: str = "v1") -> dict:
    """CPU ms per transition once updates run: the defaults against the reference, interleaved.

    Four configurations x (baseline, uncertainty-aware; the aware condition the profile's first MC
    condition) are run ``reps`` times in turn in this one process (one torch thread), each ``warmup``
    transitions of random actions then ``steps`` transitions with updates; the figure is the median CPU
    time per transition after the warm-up. ``reference``: the end-to-end CNN of the project's start;
    ``v1``: profile ``first``; ``edition2``: profile ``profile`` as it runs (its pinned numerics);
    ``new``: the same agent at the defaults' numerics (``default_numerics``, ``default_estimator``), whose
    ratios are the goals' ``rl_speedup_vs_reference`` and ``rl_aware_over_baseline``.
    """
    import torch

    from uarl.imitation.model import ResNet18Dropout
    from uarl.imitation.train import member_file, save_checkpoint

    torch.set_num_threads(1)
    study_p = config.load(first)  # the first study's configuration
    study_new = config.load(profile)  # the profile's (the second edition's agent, schedule and estimator)

    def base_of(s) -> dict:
        aware = next((c for c in s.conditions if c.risk is not None and c.l_risk > 0 and c.risk.estimator.startswith("mc_dropout")),
                     None)
        aware = aware.model_dump(mode="json") if aware is not None else json.loads(json.dumps(REFERENCE_AWARE))
        aware["seeds"] = None
        return {"env": s.env.model_dump(mode="json"), "algo": {**s.algo.model_dump(mode="json"),
                "learning_starts": warmup, "buffer_size": 5000},
                "run": {**s.run.model_dump(mode="json"), "total_steps": warmup + steps, "checkpoint_every": 10**9,
                        "seeds": [0], "max_recorded": 0, "eval_episodes_per_map": 0}, "conditions": [{"name": "baseline"}, aware]}

    base = base_of(study_p)  # a dump holds the options other algorithms have at their defaults: valid
    edition2 = base_of(study_new)
    numerics = default_numerics()
    new = {**_merge(edition2, numerics), "conditions": list(edition2["conditions"])}  # its own list: the profile's stays
    risk = new["conditions"][1]["risk"]
    if risk["estimator"] in ("mc_dropout", "mc_dropout_fast"):  # the profile's MC dropout, as the defaults run it
        new["conditions"][1] = {**new["conditions"][1], "risk": default_estimator(risk["params"]["p"], risk["params"]["N"])}
    configs = {"reference": config.validate(_merge(base, REFERENCE)), "v1": config.validate(base),
               "edition2": config.validate(edition2), "new": config.validate(new),
               # the perception observation: the perception network's affordances (and the privileged reference's)
               "perception": config.validate(_merge(edition2, {"algo": {"encoder": "perception"}})),
               "privileged": config.validate(_merge(edition2, {"algo": {"encoder": "privileged"}}))}
    print(f"== RL CPU ms per transition ({steps} transitions after {warmup}, {reps} interleaved reps, one thread; "
          f"v1 = profile {first}; edition2 = profile {profile}: {study_new.algo.name}, {study_new.algo.encoder}, "
          f"{study_new.algo.encoder_dtype}{' compiled' if study_new.algo.encoder_compile else ''}, risk_every "
          f"{study_new.run.risk_every} {study_new.run.risk_schedule}, estimator {edition2['conditions'][1]['risk']}; "
          f"new = that agent at the defaults' numerics {numerics}, estimator {new['conditions'][1]['risk']}) ==")
    ms: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as d:
        il = artifacts.Artifact(root=Path(d), name="il", kind="imitation", params={"bench": True})
        il.ensure(lambda out: save_checkpoint(ResNet18Dropout(0.3, width=width), study_p.il, out / member_file(0)))
        from uarl.perception import model as perception_model

        perception = artifacts.Artifact(root=Path(d), name="perception", kind="perception", params={"bench": True})
        perception.ensure(lambda out: perception_model.save(perception_model.network(study_new.perception.width),
                                                            out / perception_model.MODEL))
        for rep in range(reps):
            for label, study in configs.items():
                P = SimpleNamespace(profile="bench", rl=Path(d) / f"rl{rep}", require_clean=False)
                for spec, kind in zip(rl.specs(study, P, il, il, perception), ("baseline", "aware")):
                    torch.manual_seed(rep)
                    out = rl.run(spec, threads=1)
                    ms.setdefault(f"{label}_{kind}", []).append(spec.artifact.manifest()["cpu_ms_per_transition"])
                    shutil.rmtree(out)
            print("  rep", rep + 1, {k: round(v[-1], 1) for k, v in ms.items()})
    med = {k: float(np.median(v)) for k, v in ms.items()}
    def ratio(a: str, b: str) -> float:
        return float(np.median(np.array(ms[a]) / np.array(ms[b])))

    res = {
        "rl_new_config": f"profile {profile}'s agent at the defaults' numerics",
        "rl_new_numerics": {**numerics, "aware_risk": configs["new"].conditions[1].risk.model_dump(mode="json")},
        "rl_v1_baseline_transitions_per_cpu_s": 1000 / med["v1_baseline"],
        "rl_v1_aware_over_baseline": ratio("v1_aware", "v1_baseline"),
        "rl_v1_speedup_vs_reference": ratio("reference_baseline", "v1_baseline"),
        "rl_reference_transitions_per_cpu_s": 1000 / med["reference_baseline"],
        "rl_baseline_transitions_per_cpu_s": 1000 / med["new_baseline"],
        "rl_reference_aware_transitions_per_cpu_s": 1000 / med["reference_aware"],
        "rl_aware_transitions_per_cpu_s": 1000 / med["new_aware"],
        "rl_speedup_vs_reference": ratio("reference_baseline", "new_baseline"),
        "rl_aware_speedup_vs_reference": ratio("reference_aware", "new_aware"),
        "rl_aware_over_baseline": ratio("new_aware", "new_baseline"),
        "rl_edition2_config": f"profile {profile}",
        "rl_edition2_speedup_vs_reference": ratio("reference_baseline", "edition2_baseline"),
        "rl_edition2_aware_over_baseline": ratio("edition2_aware", "edition2_baseline"),
        "rl_cpu_ms_per_transition": {k: [round(x, 2) for x in v] for k, v in ms.items()},
        "rl_perception_baseline_ms_per_transition": med["perception_baseline"],
        "rl_perception_over_edition2_baseline": ratio("perception_baseline", "edition2_baseline"),
        "rl_perception_aware_over_baseline": ratio("perception_aware", "perception_baseline"),
        "rl_privileged_baseline_ms_per_transition": med["privileged_baseline"],
    }
    for k, v in med.items():
        print(f"  {k:20s} {v:6.1f} ms/transition  ({1000 / v:5.1f} transitions per CPU-s)")
    print(f"  new (the defaults) / reference speed-up: baseline {res['rl_speedup_vs_reference']:.2f}x (goal >= 7), "
          f"aware {res['rl_aware_speedup_vs_reference']:.2f}x; aware / baseline cost {res['rl_aware_over_baseline']:.2f} "
          f"(goal <= 1.6; the first study's configuration: {res['rl_v1_aware_over_baseline']:.2f})")
    print(f"  edition2 (profile {profile}, its pinned numerics): baseline {res['rl_edition2_speedup_vs_reference']:.2f}x the "
          f"reference, aware / baseline {res['rl_edition2_aware_over_baseline']:.2f}")
    print(f"  perception observation (edition2's agent on the perception network's affordances): baseline "
          f"{med['perception_baseline']:.1f} ms = {res['rl_perception_over_edition2_baseline']:.2f}x edition2's baseline "
          f"{med['edition2_baseline']:.1f} ms (goal <= 1), aware / baseline {res['rl_perception_aware_over_baseline']:.2f}; "
          f"privileged reference baseline {med['privileged_baseline']:.1f} ms")
    # the profile's RL work at its own configuration's costs
    n_runs = {c.name: len(study_new.seeds_of(c)) for c in study_new.conditions}
    cost = {c.name: med["edition2_aware"] if (c.risk is not None and c.risk.estimator.startswith("mc_dropout")) else med["edition2_baseline"]
            for c in study_new.conditions}
    core_h = sum(n_runs[c] * study_new.run.total_steps * cost[c] for c in n_runs) / 1000 / 3600
    cores = os.cpu_count() or 1
    res.update({"paper_rl_core_hours_estimate": core_h, "paper_rl_wall_hours_estimate_here": core_h / min(cores, sum(n_runs.values())),
                "paper_rl_runs": sum(n_runs.values()), "paper_rl_transitions_per_run": study_new.run.total_steps})
    print(f"  {profile} profile RL: {sum(n_runs.values())} runs x {study_new.run.total_steps} transitions ~ {core_h:.2f} core-hours, "
          f"~{res['paper_rl_wall_hours_estimate_here']:.2f} h wall on {cores} cores")
    return res


EDITION3_RECIPE = ("drive6", "demo_bc1_frozen")
"""The agent the third edition would run on: the tuning round and configuration of its recipe (RULE.md version 2)."""
EDITION3_L_RISK = 0.02


def edition3_arms(l_risk: float = EDITION3_L_RISK) -> dict[str, dict]:
    """The third edition's arms as overrides of the recipe's study (the issue's design: the reward differs, except
    the last two): ``baseline``; ``uncertainty_aware`` (the paper's MC dropout, p 0.3, N 20); ``constant`` (the
    information-free speed penalty; one of the dose-response's doses, each costing the same); ``oracle`` (the
    ground-truth time-to-collision positive control, either gain); ``lagrangian`` (the constrained agent);
    ``from_scratch`` (the baseline without the demonstrations)."""
    risk = {"uncertainty_aware": {"estimator": "mc_dropout", "params": {"p": MC_P, "N": MC_N}},
            "constant": {"estimator": "constant", "params": {"g": 0.1}}, "oracle": {"estimator": "oracle"}}
    arms = {"baseline": {}}
    arms.update({n: {"conditions": [{"name": "baseline"}, {"name": n, "l_risk": l_risk, "risk": r}]} for n, r in risk.items()})
    arms["lagrangian"] = {"algo": {"lagrangian": {"budget": 25.0, "error": "relative"}}}
    arms["from_scratch"] = {"algo": {"demonstrations": None, "actor_warmup": 0, "action_noise": 0.15}}
    return arms


EDITION3_CANDIDATES = {"uncertainty_aware_aligned": ("uncertainty_aware", {"run": {"risk_schedule": "aligned"}})}
"""Other numerics for an arm, timed beside it (not arms): the same estimator, parameters and ``risk_every``, the
environments' MC passes batched into one forward every k-th step of the vector env (``run.risk_schedule:
aligned``) instead of each environment's own k-th step (``episode``, the second edition's)."""


EDITION3_RUNS = {"baseline": 1, "uncertainty_aware": 1, "constant": 5, "oracle": 2, "lagrangian": 1, "from_scratch": 1}
"""Runs of each arm per seed in the issue's design: 5 constant doses (the matched one among them), the oracle at two
gains; each dose and gain costs what its arm costs."""


def edition3_cost(ms: dict[str, float], seeds: int, transitions: int, cores: int, runs_per_arm=None) -> dict:
    """The cost model: CPU hours of ``seeds`` seeds of every arm at ``ms`` CPU ms per transition, and the wall hours on
    ``cores`` one-thread workers: the runs spread over the workers (never more workers than runs), and never less than
    the longest run alone (a run is one process)."""
    runs_per_arm = runs_per_arm or EDITION3_RUNS
    runs = seeds * sum(runs_per_arm.values())
    cpu_h = seeds * transitions * sum(n * ms[a] for a, n in runs_per_arm.items()) / 1000 / 3600
    longest = transitions * max(ms[a] for a in runs_per_arm) / 1000 / 3600
    return {"runs": runs, "transitions": runs * transitions, "cpu_hours": cpu_h, "longest_run_hours": longest,
            "wall_hours": max(cpu_h / min(cores, runs), longest)}


def mc_profile(width: int = 32, N: int = MC_N, reps: int = 15) -> dict:
    """What one MC-dropout call costs (one image, ``N`` passes, eager float32 as ``mc_dropout`` runs it, one thread):
    the multiply-accumulates of a pass after the stem it shares (counted with forward hooks on every convolution
    and linear layer) and the CPU ms of ``mc_samples``, so the FLOP rate it reaches."""
    import torch

    from uarl.imitation.model import ResNet18Dropout
    from uarl.imitation.uncertainty import mc_samples

    model = ResNet18Dropout(MC_P, width=width).eval()
    img = (np.random.default_rng(0).random((1, 3, 64, 64)) * 255).astype(np.uint8)
    count = [0]

    def hook(mod, inp, out):
        k = mod.in_channels // mod.groups * mod.kernel_size[0] * mod.kernel_size[1] if isinstance(mod, torch.nn.Conv2d) \
            else mod.in_features
        count[0] += out.numel() * k

    hooks = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear))]
    with torch.no_grad():
        h = model.features_stem(torch.from_numpy(img).float() / 255)
        count[0] = 0
        model.from_stem(h)
    for hk in hooks:
        hk.remove()
    macs = count[0]
    with torch.no_grad():
        for _ in range(3):
            mc_samples(model, img, N)
        t = []
        for _ in range(reps):
            t0 = time.process_time()
            mc_samples(model, img, N)
            t.append(time.process_time() - t0)
    ms = 1000 * float(np.median(t))
    return {"mmac_per_pass_after_stem": macs / 1e6, "ms_per_call": ms, "gflops": 2 * N * macs / ms / 1e6}


def bench_edition3(steps: int = 300, warmup: int = 200, reps: int = 3, width: int = 32, recipe=EDITION3_RECIPE,
                   seeds=(10, 20), clusters=(2, 64), demo_transitions: int = 400) -> dict:
    """CPU ms per transition of every arm of the third edition on the winner's recipe (one torch thread, the arms
    interleaved ``reps`` times, each ``warmup`` transitions then ``steps`` with updates), the share of the aware
    arm's MC-dropout passes, and the edition's cost by ``edition3_cost`` for ``seeds`` seeds on ``clusters`` cores.

    The recipe's demonstrations are kept as its options say (share, cloning term, Q-filter) on a short dataset
    (``demo_transitions``: a batch costs the same whatever the dataset's size), with a one-epoch clone, a 10-step critic
    warm-up and no actor freeze: the steady state of most of a run's updates."""
    import torch

    from uarl.imitation.model import ResNet18Dropout
    from uarl.imitation.train import member_file, save_checkpoint
    from uarl.perception import model as perception_model

    torch.set_num_threads(1)
    round_spec = tuning.load_round(recipe[0])
    [cfg] = [c for c in round_spec["configs"] if c["name"] == recipe[1]]
    study = tuning.study_of(round_spec, cfg)
    dump = study.model_dump(mode="json")
    demo = dump["algo"]["demonstrations"]
    base = {**dump, "algo": {**dump["algo"], "learning_starts": warmup, "buffer_size": 5000, "actor_warmup": 0,
                             "demonstrations": {**demo, "data": {**demo["data"], "transitions": demo_transitions}, "clone_epochs": 1,
                                                "critic_warmup": 10}},
            "run": {**dump["run"], "total_steps": warmup + steps, "checkpoint_every": 10**9, "seeds": [0], "max_recorded": 0,
                    "eval_episodes_per_map": 0},
            "conditions": [{"name": "baseline"}]}
    for k in ("results", "risk_study", "prereg"):
        base.pop(k, None)
    studies = {}
    arms = edition3_arms()
    for name, (arm, extra) in EDITION3_CANDIDATES.items():
        arms[name] = _merge(arms[arm], extra)
    for arm, o in arms.items():
        spec = _merge(base, {k: v for k, v in o.items() if k != "conditions"})
        studies[arm] = config.validate({**spec, "conditions": o.get("conditions", base["conditions"])})
    condition_of = {**{a: a for a in ("uncertainty_aware", "constant", "oracle")},
                    **{n: arm for n, (arm, _) in EDITION3_CANDIDATES.items()}}
    print(f"== the third edition's arms on {recipe[1]} (round {recipe[0]}: {study.algo.name}, {study.algo.encoder} on "
          f"{study.perception.affordances}, history {study.algo.history}, risk_every {study.run.risk_every} "
          f"{study.run.risk_schedule}): CPU ms per transition ({steps} after {warmup}, {reps} interleaved reps, one thread; "
          f"{artifacts.machine()['cpu']}) ==")
    ms: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as d:
        il = artifacts.Artifact(root=Path(d), name="il", kind="imitation", params={"bench": True})
        il.ensure(lambda out: save_checkpoint(ResNet18Dropout(MC_P, width=width), study.il, out / member_file(0)))
        perception = artifacts.Artifact(root=Path(d), name="perception", kind="perception", params={"bench": True})
        perception.ensure(lambda out: perception_model.save(perception_model.network(study.perception.width),
                                                            out / perception_model.MODEL, study.perception.affordances))
        for rep in range(reps):
            for arm, s in studies.items():
                P = SimpleNamespace(profile="bench", rl=Path(d) / f"rl{rep}", require_clean=False)
                for spec in rl.specs(s, P, il, il, perception):
                    if spec.condition.name != condition_of.get(arm, "baseline"):
                        continue
                    torch.manual_seed(rep)
                    out = rl.run(spec, threads=1)
                    ms.setdefault(arm, []).append(spec.artifact.manifest()["cpu_ms_per_transition"])
                    shutil.rmtree(out)
            print("  rep", rep + 1, {k: round(v[-1], 1) for k, v in ms.items()})
    med = {k: float(np.median(v)) for k, v in ms.items()}
    aware_over = float(np.median(np.array(ms["uncertainty_aware"]) / np.array(ms["baseline"])))
    res = {"edition3_recipe": list(recipe), "edition3_ms_per_transition": med, "edition3_aware_over_baseline": aware_over,
           "edition3_mc_ms_per_transition": med["uncertainty_aware"] - med["baseline"], "edition3_cost": {}}
    print("  " + ", ".join(f"{a} {v:.1f} ms" for a, v in med.items()))
    print(f"  aware / baseline {aware_over:.2f} (goal <= 2): the MC-dropout passes add {res['edition3_mc_ms_per_transition']:.1f} "
          f"ms to the baseline's {med['baseline']:.1f}")
    prof = mc_profile(width)
    images = 1.0 / study.run.risk_every  # frames scored per transition (every k-th step of each environment)
    gflop = images * 2 * MC_N * prof["mmac_per_pass_after_stem"] / 1000
    need = gflop / (med["baseline"] / 1000)  # the MC passes within one baseline transition: aware / baseline <= 2
    res.update({"edition3_mc_profile": prof, "edition3_mc_gflop_per_transition": gflop, "edition3_gflops_for_ratio_2": need})
    print(f"  one MC call (1 image, N {MC_N}, eager float32): {prof['mmac_per_pass_after_stem']:.1f} MMAC per pass after the "
          f"shared stem, {prof['ms_per_call']:.1f} ms = {prof['gflops']:.1f} GFLOP/s; {gflop:.2f} GFLOP per transition "
          f"({images:g} frames at risk_every {study.run.risk_every}): aware / baseline <= 2 "
          f"needs {need:.0f} GFLOP/s")
    for name, (arm, extra) in EDITION3_CANDIDATES.items():
        r = float(np.median(np.array(ms[name]) / np.array(ms["baseline"])))
        res[f"edition3_{name}_over_baseline"] = r
        print(f"  {name} ({arm} with {extra}) / baseline {r:.2f}")
    for n in seeds:
        for cores in clusters:
            c = edition3_cost({a: med[a] for a in EDITION3_RUNS}, n, study.run.total_steps, cores)
            res["edition3_cost"][f"seeds{n}_cores{cores}"] = c
            print(f"  {n} seeds x {sum(EDITION3_RUNS.values())} runs x {study.run.total_steps:,} transitions: "
                  f"{c['cpu_hours']:.0f} CPU hours, {c['wall_hours']:.1f} h wall on {cores} cores")
    return res


SECTIONS = {"sim": bench_sim, "data": bench_data, "mc": bench_mc, "rl": bench_rl, "edition3": bench_edition3}


BENCH_JSON = "build/bench/bench.json"


def main(argv: list[str]) -> int:
    """Run the sections (all by default), print them, and write ``build/bench/bench.json``."""
    import torch

    from uarl.paths import ROOT
    from uarl.precision import native_bf16

    names = argv or list(SECTIONS)
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        print(f"unknown sections {unknown}; known: {list(SECTIONS)}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)  # one thread per process: 2 threads per run were 5-20x slower here
    dev = device("auto")
    out: dict = {"sections": names, "device": str(dev), "device_name": torch.cuda.get_device_name(0) if dev.type == "cuda" else artifacts.machine()["cpu"] or platform.machine(),
                 "machine": artifacts.machine(), "native_bf16": native_bf16(),
                 "cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(), "git_commit": artifacts.git_commit(),
                 "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    for n in names:
        res = SECTIONS[n]()
        if isinstance(res, dict):
            out.update(res)
    path = ROOT / BENCH_JSON
    path.parent.mkdir(parents=True, exist_ok=True)
    with artifacts.atomic_path(path) as tmp:
        tmp.write_text(json.dumps(out, indent=2, sort_keys=True) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
