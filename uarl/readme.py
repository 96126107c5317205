"""Keep the README's result blocks in step with the committed figures and tables.

The README leads with the study's answer, the headline table, the claims ledger and the
scale of the committed results. Those numbers are not typed by hand: each lives between
``<!-- uarl:NAME -->`` and ``<!-- /uarl:NAME -->`` and is generated from ``figures/``
(written by ``07_results``)::

    python -m uarl.readme           # rewrite the blocks from figures/
    python -m uarl.readme --check   # exit 1 (naming the blocks) if the README is out of date

A test runs the check, so a commit whose README disagrees with its figures fails CI.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from uarl import config, encoders
from uarl.analysis import prereg
from uarl.artifacts import atomic_path
from uarl.procedures.tuning import COMPARISON

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"(<!-- uarl:(?P<name>[a-z_]+) -->\n)(?P<body>.*?)(<!-- /uarl:(?P=name) -->)", re.S)


def _ci(v, lo, hi, fmt="{:.2f}", pct=False) -> str:
    f = (lambda x: f"{x:+.1%}") if pct else fmt.format
    if not np.isfinite(v):
        return "-"
    return f"{f(v)} [{f(lo)}, {f(hi)}]" if np.isfinite(lo) and np.isfinite(hi) else f"{f(v)}"


def headline_block(figures: Path) -> str:
    h = pd.read_csv(figures / "headline.csv").set_index("condition")
    g = lambda r, c: r[c] if c in r.index else np.nan  # noqa: E731
    lines = ["| condition | l_risk | seeds | mean collision speed (m/s) | vs baseline | vs constant (same l_risk) "
             "| damage per km | mean speed (m/s) | distance per episode (m) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for cond, r in h.iterrows():
        lines.append(
            f"| `{cond}` | {r['l_risk']:g} | {int(r['seeds'])} "
            f"| {_ci(r['mean_collision_speed'], r['mean_collision_speed_ci_low'], r['mean_collision_speed_ci_high'])} "
            f"| {_ci(g(r, 'mean_collision_speed_vs_baseline'), g(r, 'mean_collision_speed_vs_baseline_ci_low'), g(r, 'mean_collision_speed_vs_baseline_ci_high'), pct=True)} "
            f"| {_ci(g(r, 'mean_collision_speed_vs_constant'), g(r, 'mean_collision_speed_vs_constant_ci_low'), g(r, 'mean_collision_speed_vs_constant_ci_high'), pct=True)} "
            f"| {_ci(r['damage_per_km'], r['damage_per_km_ci_low'], r['damage_per_km_ci_high'], '{:.1f}')} "
            f"| {_ci(r['mean_speed'], r['mean_speed_ci_low'], r['mean_speed_ci_high'])} "
            f"| {_ci(r['distance_per_episode'], r['distance_per_episode_ci_low'], r['distance_per_episode_ci_high'], '{:.1f}')} |")
    return "\n".join(lines) + "\n"


def claims_block(figures: Path) -> str:
    c = pd.read_csv(figures / "claims.csv")
    lines = ["| # | the paper's claim | this study | verdict |", "|---|---|---|---|"]
    for _, r in c.iterrows():
        lines.append(f"| {r['#']} | {r['claim']} | {r['ours']} | **{r['verdict']}** |")
    return "\n".join(lines) + "\n"


LEAD_SECTIONS = ("Primary comparison", "Positive control")
"""The sections of a second-edition ``answer.md`` the README shows whole (the verdicts the issue names)."""


def answer_block(figures: Path, primary: int = 4) -> str:
    """The answer's lead lines; the rest counted, in answer.md. A second-edition answer (``## `` sections,
    ``uarl.analysis.answer.registered``): its opening lines (the protocol's state, an interim warning, the seeds
    needed) and every line of the primary comparison (superiority, TOST, resolution) and of the positive
    control. The first study's (no sections): its first ``primary`` lines."""
    text = (figures / "answer.md").read_text().splitlines()
    section, lines, rest = None, [], 0
    sectioned = any(line.startswith("## ") for line in text)
    for line in text:
        if line.startswith("## "):
            section = line[3:].strip()
        elif line.startswith("- "):
            lead = (section is None or section.startswith(LEAD_SECTIONS)) if sectioned else len(lines) < primary
            if lead:
                lines.append(line)
            else:
                rest += 1
    where = figures.relative_to(ROOT) if figures.is_relative_to(ROOT) else figures
    what = "the secondary tests, doses, deployment and mechanism" if sectioned else "the frontier tests"
    more = [f"- ... {rest} more ({what}) in `{where}/answer.md`"] if rest > 0 else []
    return "\n".join(lines + more) + "\n"


def final_answer(figures: Path) -> bool:
    """A second-edition answer that is final: ``answer.md`` exists without the interim line (every
    condition at its pre-registered seeds); an interim one (``make figures`` while the study runs) is not."""
    from uarl.analysis.answer import INTERIM

    answer = figures / "answer.md"
    return answer.exists() and not any(line.startswith(INTERIM) for line in answer.read_text().splitlines())


def recorded_manifests(profile: str, root: Path = ROOT) -> list[dict]:
    """The manifests of a study's committed records (``results/<profile>/runs/*/manifest.json``), by name."""
    return [json.loads(m.read_text()) for m in sorted((root / "results" / profile / "runs").glob("*/manifest.json"))]


def planned_runs(study) -> int:
    """The study's pre-registered runs: every condition's seeds."""
    return sum(len(study.seeds_of(c)) for c in study.conditions)


SECOND_ALGORITHM = "paper_sac"
"""The profile of the issue's second algorithm, whose answer the README shows beside the lead one."""


def second_answer_block(figures: Path, profile: str = SECOND_ALGORITHM, root: Path = ROOT) -> str:
    """The second algorithm's answer (``answer_block`` of its profile's figures) once it is final; until
    then where it stands, from the committed records alone, so that the interim answer ``make figures``
    writes meanwhile leaves the README as it is."""
    study = config.load(profile)
    figs = root / study.figures_dir
    if final_answer(figs):
        return answer_block(figs)
    runs = recorded_manifests(profile, root)
    total = planned_runs(study)
    return (f"- not final: {len(runs)} of the {total} pre-registered {study.algo.name.upper()} runs are recorded; "
            f"its answer appears here once every condition has its seeds (an interim one from `make figures` "
            f"stays in `{figs.relative_to(root)}/answer.md`)\n")


def scale_block(figures: Path) -> str:
    man = json.loads((figures / "manifest.json").read_text())
    cost = pd.read_csv(figures / "study_cost.csv").set_index("condition")
    a = cost.loc["all"]
    seeds = sorted(set(man["params"]["run"]["seeds"]).union(
        *(c.get("seeds") or [] for c in man["params"].get("conditions", []))))
    return (f"{man['scale']} (seeds {seeds[0]}-{seeds[-1]}); {int(a['runs'])} runs, {int(a['transitions']):,} transitions, "
            f"{a['wall_hours']:.1f} h of wall time (two runs at a time), CPU {a['cpu_ms_min']:.0f}-{a['cpu_ms_max']:.0f} ms "
            f"per transition (median {a['cpu_ms_per_transition']:.0f}); machine: {a['machines']}; runs from commit(s) "
            f"{a['commits']}; figures read from the {man['read_from']} (their commit: the figures' manifest.json)."
            + learned_sentence(figures) + "\n")


def learned_sentence(figures: Path) -> str:
    path = figures / "study_learned.csv"
    if not path.exists():
        return ""
    d = pd.read_csv(path)
    bad = d[~d["learned_to_drive"].astype(bool)]
    return (f" {int(d['learned_to_drive'].sum())} of {len(d)} runs learned to drive (last-tenth distance per episode "
            f"{d['ratio_to_random'].min():.1f}-{d['ratio_to_random'].max():.1f}x the random policy's "
            f"{d['random_mean_distance'].iloc[0]:.1f} m; bar 3x)"
            + ("" if bad.empty else "; failed: " + ", ".join(f"{r.condition} seed {r.seed}" for r in bad.itertuples())) + ".")


def competence_block(figures: Path) -> str:
    """How every policy drives (``figures/competence.csv``, 08_competence on the lead profile): one row
    per policy, the rates per map (training maps, then the held-out map)."""
    t = pd.read_csv(ROOT / "figures" / "competence.csv")
    maps = list(dict.fromkeys(t["map"]))
    per = " / ".join(maps)
    lines = [f"| policy | seeds | success rate ({per}) | limit rate | off road | collision | distance per episode (m) |",
             "|---|---|---|---|---|---|---|"]
    # the references, the studies' agents and the perception agents; the earlier tuning configurations are in
    # results/tuning/summary.md
    shown = [p for p in dict.fromkeys(t["policy"]) if not p.startswith("tuning ") or "perception" in p]
    for policy, g in t[t["policy"].isin(shown)].groupby("policy", sort=False):
        g = g.set_index("map").reindex(maps)
        f = lambda c, fmt="{:.2f}": " / ".join(fmt.format(v) for v in g[c])  # noqa: E731
        seeds = int(g["seeds"].iloc[0]) if g["seeds"].iloc[0] == g["seeds"].iloc[0] else 0
        lines.append(f"| {policy} | {seeds or '-'} | {f('success_rate')} | {f('limit_rate')} | {f('off_road_rate')} "
                     f"| {f('collision_rate')} | {f('distance_per_episode', '{:.0f}')} |")
    return "\n".join(lines) + "\n"


DRIVE_REFERENCES = ("expert", "il", "random")


def best_perception(summary: pd.DataFrame) -> list[str]:
    """Per algorithm, the perception configuration with the highest score of the tuning table (``RULE.md`` version 2,
    at least 3 seeds): the agents the README shows; every other one is in ``results/tuning/README.md``."""
    sees = summary["encoder"].map(lambda e: encoders.get(e).affordances and encoders.get(e).study_agent)  # the camera's affordances
    t = summary[sees & (summary["seeds"] >= 3) & (summary["rule"] >= 2)]
    best = [g.sort_values("score", ascending=False, kind="stable").iloc[0] for _, g in t.groupby("algo", sort=True)]
    # a name several rounds give to other parameters is labelled round/config (``tuning.evaluation_sources``)
    return [n for r in best for n in (r["config"], f"{r['round']}/{r['config']}")]


DRIVE_CONTEXT = ("perception_ddpg_h2_g99", "clone_perception_lane_view", "privileged_ddpg", "clone_privileged_lane_view")
"""Beside the best agents, the rows that say what they are worth: the best agent from scratch on the camera
(rounds drive1-drive4), the clone alone on what the best agent sees (no RL), and the same two on the
simulator's state (the references)."""


def _drives(policy: str, agents: list[str]) -> bool:
    """The competence rows the README shows: the reference policies, the second edition's baseline, the best
    perception agents (``agents``) and ``DRIVE_CONTEXT``; every other row is in ``figures/competence.md``."""
    names = (*agents, *DRIVE_CONTEXT)
    return (policy in DRIVE_REFERENCES or policy.startswith("baseline (")
            or policy.startswith((*(f"tuning {a} (" for a in names), *(f"reference, privileged state: {a} (" for a in names))))


def drive_block(figures: Path) -> str:
    """Who can drive (``figures/competence.csv``), in a few rows: success rate per map, off road, collisions."""
    t = pd.read_csv(ROOT / "figures" / "competence.csv")
    maps = list(dict.fromkeys(t["map"]))
    per = " / ".join(maps)
    lines = [f"| policy | seeds | success ({per}) | off road | collision |", "|---|---|---|---|---|"]
    agents = best_perception(pd.read_csv(ROOT / "results" / "tuning" / "summary.csv"))
    for policy, g in t[t["policy"].map(lambda p: _drives(p, agents))].groupby("policy", sort=False):
        g = g.set_index("map").reindex(maps)
        f = lambda c: " / ".join(f"{v:.2f}" for v in g[c])  # noqa: E731
        seeds = int(g["seeds"].iloc[0]) if g["seeds"].iloc[0] == g["seeds"].iloc[0] else 0
        label = policy.replace(" (ddpg, this study)", " (ddpg, the second edition)")
        lines.append(f"| {label} | {seeds or '-'} | {f('success_rate')} | {f('off_road_rate')} | {f('collision_rate')} |")
    return "\n".join(lines) + "\n"


def tuning_block(figures: Path) -> str:
    """The tuning rounds' configurations (``results/tuning/summary.csv``), the winner rule's score first."""
    t = pd.read_csv(ROOT / "results" / "tuning" / "summary.csv")
    lines = ["| round/config | algorithm | observation | seeds | RULE.md | score (min train-map rate of its rule) | late off-road "
             "| late distance (m) | eval off-road track / oval | eval success large | CPU ms/transition |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in t.itertuples():
        lines.append(f"| {r.round}/{r.config} | {r.algo} | {r.encoder} | {r.seeds} | v{r.rule} | {r.score:.2f} "
                     f"| {r.late_off_road_rate:.2f} | {r.late_distance:.0f} | {r.eval_track_off_road_rate:.2f} / "
                     f"{r.eval_oval_off_road_rate:.2f} | {r.eval_large_success_rate:.2f} | {r.cpu_ms_per_transition:.1f} |")
    return "\n".join(lines) + "\n"


def algorithms_block(figures: Path) -> str:
    """The learning comparison at the chosen settings: the tuning table's rows of its comparison round."""
    t = pd.read_csv(ROOT / "results" / "tuning" / "summary.csv")
    t = t[t["round"] == COMPARISON]
    lines = ["| algorithm | config | seeds | transitions | score | limit rate track / oval / large | off road track / oval "
             "| late distance (m) | late off-road | CPU ms/transition |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in t.itertuples():
        lines.append(f"| {r.algo} | {r.config} | {r.seeds} | {r.total_steps:,} | {r.score:.2f} ± {r.score_sd:.2f} "
                     f"| {r.eval_track_limit_rate:.2f} / {r.eval_oval_limit_rate:.2f} / {r.eval_large_limit_rate:.2f} "
                     f"| {r.eval_track_off_road_rate:.2f} / {r.eval_oval_off_road_rate:.2f} | {r.late_distance:.0f} "
                     f"| {r.late_off_road_rate:.2f} | {r.cpu_ms_per_transition:.1f} |")
    return "\n".join(lines) + "\n"


def progress_block(figures: Path) -> str:
    """Where the second edition stands, per profile (``paper``, ``paper_sac``): its pre-registration, its
    pilot's runs and its study's runs recorded per condition against the pre-registered seeds (from the
    committed files alone)."""
    lines = []
    pilots = {}
    for f in sorted((ROOT / "results" / "pilot" / "rounds").glob("*.yaml")):
        spec = yaml.safe_load(f.read_text())
        pilots[spec["profile"]] = (f.stem, len(spec["seeds"]) * len(spec["conditions"]))
    algo_of_record: dict[str, int] = {}
    for m in sorted((ROOT / "results" / "pilot" / "runs").glob("*/manifest.json")):
        name = json.loads(m.read_text())["params"]["ddpg"].get("name", "ddpg")
        algo_of_record[name] = algo_of_record.get(name, 0) + 1
    for profile in ("paper", "paper_sac"):
        study = config.load(profile)
        pre = ROOT / study.figures_dir / prereg.FILE
        commit = prereg.committed_commit(pre) if pre.exists() else None
        state = (f"committed in {commit[:8]}" if commit else "written, not committed" if pre.exists() else
                 "not yet written (the pilot comes first)")
        manifests = recorded_manifests(profile)
        counts = Counter(m["params"]["condition"]["name"] for m in manifests)
        rest = ""
        if left := prereg.remaining_hours(study, manifests):
            ms = ", ".join(f"{left[k]:.1f} ms {what}" for k, what in (("ms_network", "with the IL network"), ("ms_plain", "without"))
                           if left[k] is not None)
            rest = (f"; {left['runs']} runs remain, {about(left['hours'])} on {left['cores']} cores at the recorded "
                    f"runs' CPU time per transition on the {left['machine']} (median {ms})")
        cells = [f"{c.name} {counts.get(c.name, 0)}/{len(study.seeds_of(c))}" for c in study.conditions]
        total = planned_runs(study)
        pilot, planned = pilots.get(profile, ("-", 0))
        lines += [f"- `{profile}` ({study.algo.name}): pre-registration `{pre.relative_to(ROOT)}` {state}; pilot `{pilot}` "
                  f"{algo_of_record.get(study.algo.name, 0)}/{planned} runs recorded; study runs recorded "
                  f"{sum(counts.values())}/{total} ({', '.join(cells)}){rest}"]
    return "\n".join(lines) + "\n"


def about(hours: float) -> str:
    """A remaining wall time as a reader wants it: minutes under an hour (never "about 0 h"), else hours."""
    if hours < 1:
        return f"about {max(1, round(hours * 60))} min"
    return f"about {hours:.0f} h" if hours >= 10 else f"about {hours:.1f} h"


BLOCKS = {"progress": progress_block, "answer": answer_block, "answer_sac": second_answer_block, "headline": headline_block, "claims": claims_block, "scale": scale_block,
          "competence": competence_block, "tuning": tuning_block, "algorithms": algorithms_block, "drive": drive_block}

DOCUMENTS = {"README.md": None, "results/paper/README.md": None, "results/paper_sac/README.md": None,
             "results/tuning/README.md": None, "results/v1/README.md": "results/v1/figures"}
"""The documents whose generated blocks this module keeps, each with the figures it reads (None: the lead's)."""


def render(text: str, figures: Path) -> str:
    def sub(m):
        name = m.group("name")
        if name not in BLOCKS:
            raise ValueError(f"README block <!-- uarl:{name} --> is unknown; known: {sorted(BLOCKS)}")
        return m.group(1) + BLOCKS[name](figures) + m.group(4)
    return BLOCK.sub(sub, text)


def stale_blocks(readme: Path, figures: Path) -> list[str]:
    text = readme.read_text()
    new = render(text, figures)
    old_blocks = {m.group("name"): m.group("body") for m in BLOCK.finditer(text)}
    new_blocks = {m.group("name"): m.group("body") for m in BLOCK.finditer(new)}
    return [n for n in old_blocks if old_blocks[n] != new_blocks[n]]


def lead_figures(root: Path = ROOT) -> Path:
    """The figures the README leads with: the second edition's (``figures/``) once it has a final answer
    (every condition at its pre-registered seeds), until then the first study's (``results/v1/figures``);
    an interim answer (``make figures`` while the study runs) leaves the lead where it is."""
    return root / "figures" if final_answer(root / "figures") else root / "results" / "v1" / "figures"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="only report blocks that differ from the figures")
    ap.add_argument("--readme", type=Path, default=None, help="one document (default: every one of DOCUMENTS)")
    ap.add_argument("--figures", type=Path, default=None)
    args = ap.parse_args(argv)
    docs = ({args.readme: args.figures or lead_figures()} if args.readme else
            {ROOT / d: (ROOT / f if f else lead_figures()) for d, f in DOCUMENTS.items()})
    bad = 0
    for doc, figures in docs.items():
        if args.check:
            stale = stale_blocks(doc, figures)
            if stale:
                print(f"{doc}: blocks {stale} differ from {figures}; run python -m uarl.readme", file=sys.stderr)
                bad = 1
            continue
        new = render(doc.read_text(), figures)
        if new != doc.read_text():
            with atomic_path(doc) as tmp:
                tmp.write_text(new)
            print(f"updated {doc}")
    return bad


if __name__ == "__main__":
    raise SystemExit(main())
