"""A study's pre-registration, generated from its parameters, committed before its first run.

``render(study)`` writes the protocol as markdown from the validated parameters alone:
conditions (role, estimator, dose, seeds), the agent, the training length, the primary comparison
with its tests and margin, the seeds it is powered for (from the pilot's paired spread), the
secondary family, the intervals, the competence gate, the stopping rule and the notes. Nothing in
it is typed by hand, so the protocol and the parameters cannot disagree.

``require(study, P)`` (05, before any training of a study with ``prereg.required``): the file
``P.figures/prereg.md`` exists, equals ``render(study)`` and is committed (``git log`` names its
commit); the commit is returned, and ``check_records`` (07) verifies that every record's commit
descends from it (``git merge-base --is-ancestor``): no run predates its protocol.

    python -m uarl.analysis.prereg --profile paper          # write figures/prereg.md (then commit it)
    python -m uarl.analysis.prereg --profile paper --check  # 0 when the committed file is today's protocol
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from uarl import artifacts, config
from uarl.artifacts import ArtifactError
from uarl.paths import ROOT, paths
from uarl.risk.estimators import REGISTRY
from uarl.rl import algos

FILE = "prereg.md"


def planned_seeds(study) -> dict:
    """Seeds the primary comparison needs at the pilot's spread: superiority at the paper's effect and
    TOST at the margin, both at the declared power (None without a pilot spread)."""
    from uarl.analysis import stats

    p = study.prereg
    if p.pilot_sd_log_ratio is None:
        return {"superiority": None, "tost": None}
    sd = float(p.pilot_sd_log_ratio)
    return {"superiority": stats.seeds_for(stats.power_paired_t, target=p.power, effect=math.log1p(p.superiority_effect),
                                           sd=sd, alpha=p.alpha),
            "tost": stats.seeds_for(stats.power_tost, target=p.power, margin=p.equivalence_margin, sd=sd, alpha=p.alpha)}


LONG_HOURS = 60


def runs_network(condition) -> bool:
    """The condition's estimator runs an image network on its states (the costlier transition)."""
    return condition.risk is not None and REGISTRY[condition.risk.estimator].runs_network


def planned_hours(study) -> float | None:
    """The plan's wall time from the measured costs per transition (None where they are not set)."""
    p = study.prereg
    if p.ms_per_transition is None or p.ms_per_transition_il is None:
        return None
    ms = sum(len(study.seeds_of(c)) * study.run.total_steps
             * (p.ms_per_transition_il if runs_network(c) else p.ms_per_transition)
             for c in study.conditions)
    return ms / 3.6e6 / p.parallel_runs


def remaining_hours(study, manifests: list[dict]) -> dict | None:
    """What is left of the plan, at the recorded runs' own costs: the runs not yet recorded and their wall
    time on ``prereg.parallel_runs`` cores, each at the median ``cpu_ms_per_transition`` of the recorded runs of
    its kind (with or without an image network, ``runs_network``) on the machine of the latest record (all
    machines where that one has no run of the kind). None when nothing is recorded or nothing remains."""
    by_name = {c.name: c for c in study.conditions}
    recs = [m for m in manifests if m.get("params", {}).get("condition", {}).get("name") in by_name
            and m.get("cpu_ms_per_transition") is not None]
    counts = Counter(m["params"]["condition"]["name"] for m in recs)
    left = {c.name: max(0, len(study.seeds_of(c)) - counts[c.name]) for c in study.conditions}
    if not recs or not sum(left.values()):
        return None
    machine = max(recs, key=lambda m: str(m.get("created", "")))["machine"]["cpu"]
    ms: dict[bool, float] = {}
    for net in (True, False):
        kind = [m for m in recs if runs_network(by_name[m["params"]["condition"]["name"]]) == net]
        here = [m for m in kind if m["machine"]["cpu"] == machine] or kind
        if here:
            ms[net] = float(np.median([m["cpu_ms_per_transition"] for m in here]))
    needed = {runs_network(by_name[n]) for n, k in left.items() if k}
    if not needed <= set(ms):
        return None  # a kind of run with no recorded cost yet
    hours = sum(k * study.run.total_steps * ms[runs_network(by_name[n])] for n, k in left.items()) / 3.6e6
    return {"runs": sum(left.values()), "hours": hours / study.prereg.parallel_runs, "cores": study.prereg.parallel_runs,
            "machine": machine, "ms_network": ms.get(True), "ms_plain": ms.get(False)}


def _estimator(c) -> str:
    if c.risk is None:
        return "-"
    params = ", ".join(f"{k}={v}" for k, v in sorted(c.risk.params.items()))
    return f"{c.risk.estimator}({params})" if params else c.risk.estimator


def _seeds(seeds) -> str:
    s = list(seeds)
    if s == list(range(s[0], s[0] + len(s))):
        return f"{len(s)} ({s[0]}-{s[-1]})"
    return f"{len(s)} ({', '.join(map(str, s))})"


def render(study, profile: str) -> str:
    r, p, a, run = study.results, study.prereg, study.algo, study.run
    need = planned_seeds(study)
    lines = [f"# Pre-registration: profile `{profile}`", "",
             f"Generated by `python -m uarl.analysis.prereg --profile {profile}` from `params/{profile}.yaml`; committed before the",
             "study's first run (05 refuses to train otherwise; 07 checks that every record's commit descends from",
             "this file's). Any change of these parameters changes this file: a new protocol, committed before its runs.",
             "", "## Conditions", "",
             "| condition | role | estimator | l_risk | seeds |", "|---|---|---|---|---|"]
    for c in study.conditions:
        lines.append(f"| {c.name} | {c.kind} | {_estimator(c)} | {c.l_risk:g} | {_seeds(study.seeds_of(c))} |")
    arch = ", ".join(str(x) for x in a.net_arch)
    lines += ["", "## Agent (every condition)", "",
              f"- algorithm {a.name}, encoder {a.encoder}, networks [{arch}], learning rate {a.learning_rate:g}, "
              f"gamma {a.gamma:g}, tau {a.tau:g}, batch {a.batch_size}, {a.gradient_steps} gradient step(s) per vector step, "
              f"buffer {a.buffer_size:,}, learning_starts {a.learning_starts:,}"
              + (f", exploration noise {a.action_noise:g}" if algos.get(a.name).explores_by_noise else ", entropy coefficient " + str(a.ent_coef))
              + (f" (AR(1), correlation {a.noise_correlation:g} per step)" if a.noise_correlation else "")
              + (", previous action observed" if a.previous_action else ""),
              f"- {run.total_steps:,} transitions per run, {run.n_envs} environments (maps {', '.join(study.env.train_maps)}; "
              f"held-out {study.env.heldout_map}), risk scored every {run.risk_every} steps ({run.risk_schedule} schedule)",
              f"- deployment: each final policy drives {run.eval_episodes_per_map} fixed evaluation episodes per map "
              f"(training maps and the held-out map), deterministically",
              "- common random numbers: paired runs (one seed) share the k-th episode's seed of every environment, the "
              "exploration noise of the t-th action and the replay minibatches; an estimator draws from a stream of its "
              "own (uarl.rl.crn)" if run.common_random_numbers else
              "- no common random numbers: paired runs share their seed, their streams part as their episodes do",
              ]
    hours = planned_hours(study)
    if hours is not None:
        lines.append(f"- compute: about {hours:,.0f} h of wall time at {p.parallel_runs} runs at a time "
                     f"({p.ms_per_transition:g} ms per transition, {p.ms_per_transition_il:g} with an IL-network estimator, "
                     "measured in the tuning and the pilot)"
                     + (f"; MORE than {LONG_HOURS} h: the primary pair and the positive control run first, the README "
                        "states what remains" if hours > LONG_HOURS else ""))
    lines += ["", "## Primary comparison", ""]
    if r.primary_treatment:
        lines += ["- metric: mean collision speed over all of training (m/s), per seed; effect = the relative change "
                  "exp(mean log(treatment/control)) - 1 over paired seeds",
                  f"- {r.primary_treatment} against {', '.join(r.primary_controls)}",
                  f"- superiority: two-sided paired t-test on the log ratios at alpha {p.alpha:g}; the verdict uses the "
                  "conservative interval (the union of the t and BCa 95% intervals; the percentile bootstrap is reported beside)",
                  f"- equivalence: TOST at ±{p.equivalence_margin:.2%} (two one-sided paired t-tests at alpha {p.alpha:g})",
                  f"- seeds: powered at {p.power:.0%} from the pilot's paired spread "
                  f"(sd of the log ratio {p.pilot_sd_log_ratio if p.pilot_sd_log_ratio is not None else 'not yet measured'}): "
                  f"superiority at {p.superiority_effect:+.2%} needs {need['superiority']}, TOST at ±{p.equivalence_margin:.2%} "
                  f"needs {need['tost']}"]
        by = {c.name: c for c in study.conditions}
        if need["superiority"] and need["tost"] and r.primary_treatment in by:
            have = min(len(study.seeds_of(by[n])) for n in [r.primary_treatment, *r.primary_controls[:1]] if n in by)
            want = max(need["superiority"], need["tost"])
            if have >= want:
                lines.append(f"- the primary pair runs {have} paired seeds: enough for both")
            else:
                from uarl.analysis.effects import detectable

                res = detectable(have, float(p.pilot_sd_log_ratio), power=p.power, alpha=p.alpha)  # nan below 3 seeds
                stated = (f"at {have} seeds the paired t-test detects a change beyond about -{res:.1%} with {p.power:.0%} "
                          "power" if math.isfinite(res) else f"{have} seeds are too few for a paired t-test's power")
                lines.append(f"- the primary pair runs {have} paired seeds: FEWER than the {want} both tests need: the "
                             f"protocol's resolution is stated, not its power: {stated}")
    else:
        lines.append("- none declared")
    lines += ["", "## Secondary family (Holm)", ""]
    lines += [f"- {t} against {c}" for t, c in p.secondary] or ["- none"]
    lines += ["", "## Positive control", "",
              "- the conditions with role positive_control must lie below the speed penalty's dose-response curve "
              "(the dose conditions and the control) with a conservative interval that excludes 0, at the study's seeds: "
              "damage per km at the condition's mean speed against the fitted model log y = a + b log v over every dose "
              "run, the relative residual's conservative interval (t union BCa, model refitted in every resample) below 0 "
              "(uarl.analysis.edition.dose_model); the piecewise interpolation through the dose means is reported beside; "
              "if none does, the study reports that this environment cannot reward risk information through a v^2 g "
              "penalty, and why (the mechanism analysis)",
              "", "## Other outcomes (reported, no verdict)", "",
              "- deployment: limit rate, collisions and damage per km of the final policies on the fixed evaluation "
              "episodes, per map (the held-out map included), mean over seeds with t intervals",
              "- doses on the agents' own states: each risk condition's on-policy mean g and risk penalty per km",
              f"- mechanism: the share of g's variance within speed deciles and g's AUROC for a collision within "
              f"{', '.join(map(str, r.mechanism_k))} steps, within speed strata, per seed",
              "- pairing: the correlation of paired runs' log primary metric and the seeds it saves",
              "", "## Gates and stopping", "",
              f"- competence gate: a run whose final policy reaches the limit in fewer than {p.competence_gate:.0%} of its "
              "evaluation episodes on a training map is reported as failing it, never dropped",
              "- stopping: every pre-registered seed is run; no run is dropped or repeated; interim views (fewer seeds) "
              "change nothing in this plan; the primary pair and the positive control run first",
              "", "## Notes", ""]
    lines += [f"- {n}" for n in p.notes] or ["- none"]
    return "\n".join(lines) + "\n"


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=False).stdout.strip()


def committed_commit(path: Path) -> str | None:
    """The last commit that touched ``path``, if the file is tracked and unchanged since."""
    try:
        rel = str(Path(path).resolve().relative_to(ROOT))
    except ValueError:  # outside the repository
        return None
    if _git("ls-files", rel) != rel or _git("status", "--porcelain", "--", rel):
        return None
    return _git("log", "-1", "--format=%H", "--", rel) or None


def require(study, P, profile: str) -> str | None:
    """For a study with ``prereg.required``: its committed pre-registration's commit, or an error
    saying what to do (None for a study that requires none)."""
    if not study.prereg.required:
        return None
    path = P.figures / FILE
    want = render(study, profile)
    if not path.exists():
        raise ArtifactError(f"{path}: no pre-registration; write it (python -m uarl.analysis.prereg --profile {profile}) "
                            "and commit it before the first run")
    if path.read_text() != want:
        raise ArtifactError(f"{path}: differs from the protocol of params/{profile}.yaml (parameters changed after it was "
                            f"written?): python -m uarl.analysis.prereg --profile {profile}, review, commit, then run")
    commit = committed_commit(path)
    if commit is None:
        raise ArtifactError(f"{path}: not committed: commit the pre-registration before the first run")
    return commit


NOT_FINAL = "NOT FINAL:"
"""How the protocol line of ``answer.md`` opens when the analysis is not the registered one."""


def protocol_state(study, P, profile: str, manifests: list[dict]) -> tuple[str, bool]:
    """What 07 says of the protocol behind its analysis, and whether the analysis is the registered one: the
    committed ``prereg.md`` must be what the parameters analysed render to (``render``; a margin, a seed list
    or a condition changed after the runs, in the params file or by ``-p``, makes it another analysis), and
    every record must descend from its commit. (text, final)."""
    path = P.figures / FILE
    commit = committed_commit(path)
    if commit is None:
        return f"NO committed pre-registration at {path} (exploratory)", False
    if path.read_text() != render(study, profile):
        return (f"{NOT_FINAL} the parameters analysed do not render to the protocol committed in {commit[:8]} "
                f"({path.name}: python -m uarl.analysis.prereg --profile {profile} --check): an exploratory analysis, "
                f"no verdict below is the registered one"), False
    late = check_records(commit, manifests)
    if late:
        return f"{FILE} committed in {commit[:8]}; {len(late)} records do NOT descend from it: {', '.join(late[:10])}", False
    return f"{FILE} committed in {commit[:8]}; every one of the {len(manifests)} records descends from it", True


def check_records(prereg_commit: str, manifests: list[dict]) -> list[str]:
    """Runs whose recorded commit does not descend from the pre-registration's (an empty list: none). A commit
    this repository does not hold (a sitting whose commits never landed) is named as such: such a record
    cannot be traced to its code, so it is set aside and re-trained (its run key names what determines it)."""
    bad = []
    for m in manifests:
        c = str(m.get("git_commit", "")).replace("-dirty", "")
        # merge-base --is-ancestor: 0 a descendant, 1 not one, anything else a commit git does not hold
        rc = subprocess.run(["git", "merge-base", "--is-ancestor", prereg_commit, c], cwd=ROOT,
                            capture_output=True).returncode if c else 128
        known = rc in (0, 1)
        if rc != 0:
            bad.append(f"{m.get('params', {}).get('condition', {}).get('name', '?')}_seed{m.get('seed')} "
                       f"({c[:8] or 'no commit'}{'' if known else ': not in this history'})")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m uarl.analysis.prereg", description=__doc__.split("\n")[0])
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--check", action="store_true", help="0 when the file is today's protocol and committed")
    args = ap.parse_args(argv)
    try:
        study = config.load(args.profile)
    except config.ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    P = paths(args.profile)
    path = P.figures / FILE
    if args.check:
        try:
            commit = require(study.model_copy(update={"prereg": study.prereg.model_copy(update={"required": True})}), P,
                             args.profile)
        except ArtifactError as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        print(f"{path}: the protocol of params/{args.profile}.yaml, committed in {commit[:8]}")
        return 0
    path.parent.mkdir(parents=True, exist_ok=True)
    with artifacts.atomic_path(path) as tmp:
        tmp.write_text(render(study, args.profile))
    print(f"wrote {path}: review it, commit it, then run the study")
    return 0


if __name__ == "__main__":
    sys.exit(main())
