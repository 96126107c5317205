"""The analyses a protocol can declare (``SECTIONS``) and the claims of the study's runs its ledger can hold
(``CLAIMS``), each a function of one ``uarl.analysis.protocol.Analysis``: it reads what it needs by name from
the analysis (each intermediate result computed once), writes its files under ``figures/`` and returns what
the reader is shown."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np
import pandas as pd

from uarl import artifacts, records, stages
from uarl.analysis import animation, answer, effects, examples, ledger, metrics, plots
from uarl.paths import ROOT
from uarl.rl import competence, logs

if TYPE_CHECKING:
    from uarl.analysis.protocol import Analysis


@dataclass(frozen=True)
class Section:
    """One analysis: ``run(analysis)`` computes it, writes its files and returns what the reader is shown
    (tables, figures, lines of text), in order."""

    name: str
    title: str
    text: str
    run: Callable[["Analysis"], list]



# --------------------------------------------------------------------------------------
# The sections
# --------------------------------------------------------------------------------------
def _flatness(A: Analysis) -> list:
    R, study = A.R, A.study
    flat = metrics.flatness(A.episodes[A.episodes["condition"] == A.ref], study.run.total_steps, R.flat_window)
    A.write(flat.set_index(["condition", "seed"]), "study_flatness")
    change = flat["relative_change"].mean()
    line = (f"{A.ref}: fitted change over the last {R.flat_window:.0%} of training {change:+.1%} of its mean "
            f"(seeds: {', '.join(f'{v:+.0%}' for v in flat['relative_change'])}) -> "
            + ("flat" if abs(change) <= R.flat_tolerance else f"NOT flat (tolerance {R.flat_tolerance:.0%})"))
    return [line, flat]


def _learned(A: Analysis) -> list:
    study = A.study
    random_ref = competence.random_policy_distance(list(study.env.train_maps), study.run.random_episodes_per_map, study.seed,
                                                   study.env.image_size, **study.env.env_kwargs(study.run.duration))
    learned = metrics.learned_check(A.episodes, random_ref, study.run.total_steps)
    A.write(learned.set_index(["condition", "seed"]), "study_learned")
    failed = learned[~learned["learned_to_drive"]]
    line = (f"random policy: {random_ref['distance'].mean():.1f} m per episode; {int(learned['learned_to_drive'].sum())} of "
            f"{len(learned)} runs learned to drive (ratio {learned['ratio_to_random'].min():.2f}-"
            f"{learned['ratio_to_random'].max():.2f})"
            + ("" if failed.empty else "; FAILED: " + ", ".join(f"{r.condition} seed {r.seed} ({r.ratio_to_random:.2f})"
                                                                for r in failed.itertuples())))
    return [line, learned.pivot(index="seed", columns="condition", values="ratio_to_random").round(2)]


def _per_seed(A: Analysis) -> list:
    A.write(A.per_seed.set_index(["condition", "seed", "window"]), "study_per_seed")
    return [f"common driven distance: {A.per_seed.attrs['common_distance_km']:.2f} km per run"]


KEY_METRICS = ["mean_collision_speed", "damage_per_km", "collisions_per_km", "distance_per_episode", "mean_speed"]


def _comparisons(A: Analysis) -> list:
    comp = A.comp
    A.write(comp.set_index(["treatment", "control", "window", "metric"]), "study_comparisons")
    return [comp[(comp["window"] == "all") & comp["metric"].isin(KEY_METRICS)][
        ["treatment", "control", "metric", "pairs", "mean_control", "mean_treatment", "relative_change", "relative_ci_low",
         "relative_ci_high", "p_permutation", "prob_improvement"]].round(4)]


def _headline(A: Analysis) -> list:
    headline = effects.headline(A.summary, A.comp, A.study.conditions, A.ref)
    A.write(headline, "headline")
    return [headline.T]


def _primary(A: Analysis) -> list:
    lines = effects.primary_lines(A.comp, A.R.primary_treatment, A.R.primary_controls)
    return ["\n".join(lines) if lines else "no primary comparison declared (results.primary_treatment)"]


def _dose_model(A: Analysis) -> list:
    A.write(A.model.set_index(["treatment", "x", "y"]), "dose_model")
    # Post hoc (added after the second edition's results, not pre-registered): does the power law fit its own dose
    # runs, and each signal against the constant of its l_risk moved along the fitted slope only
    A.write(A.fit_check.set_index("condition"), "dose_model_fit")
    A.write(pd.DataFrame(A.adjusted, columns=["treatment", "control", "x", "y", "window", "b", "pairs", "speed_ratio",
                                              "change", "t_low", "t_high"]).set_index("treatment"), "dose_model_adjusted")
    return [A.model]


def _tradeoff(A: Analysis) -> list:
    model = A.model[A.model["x"] == "mean_speed"] if A.protocol.fitted_dose else None
    fig = plots.tradeoff(A.per_seed[A.per_seed["window"] == "all"], A.summary, A.dose_conditions, A.conditions, model=model)
    plots.save(fig, A.figures, "fig_tradeoff", close=False)
    return [fig]


def _frontier(A: Analysis) -> list:
    front = A.front
    A.write(front.set_index(["treatment", "x", "y", "window"]), "study_frontier")
    return [A.exploratory_answer, front[front["window"] == "all"][
        ["treatment", "x", "y", "curve", "seeds", "x_treatment", "y_treatment", "y_curve", "relative_residual", "relative_ci_low",
         "relative_ci_high", "p_below"]].round(3)]


def _protocol_state(A: Analysis) -> list:
    return [f"protocol: {A.prereg_state[0]}"]


def _secondary(A: Analysis) -> list:
    second = A.secondary
    A.write(second.set_index("pair") if len(second) else pd.DataFrame({"pair": []}).set_index("pair"), "secondary")
    return [second]


def _positive_control(A: Analysis) -> list:
    pc, lines = A.positive_control
    A.write(pc.set_index("condition") if len(pc) else pd.DataFrame({"condition": []}).set_index("condition"), "positive_control")
    with artifacts.atomic_path(A.figures / "positive_control.md") as tmp:
        tmp.write_text("# Positive control (written by notebooks/07_results.py)\n\n" + "\n".join(f"- {t}" for t in lines or
                       ["no condition with role positive_control"]) + "\n")
    return ["\n".join(lines)]


def _on_policy_dose(A: Analysis) -> list:
    A.write(A.doses.set_index(["condition", "seed"]), "on_policy_dose")
    return [A.doses.groupby("condition", observed=True, sort=False)[["mean_g", "risk_cost_per_km"]].mean()]


def _deployment(A: Analysis) -> list:
    per_run, deploy = A.deployed
    if deploy is None:
        return ["not evaluated (run.eval_episodes_per_map 0)"]
    A.write(per_run.set_index(["condition", "seed", "map"]), "deployment_per_seed")
    A.write(deploy.set_index(["condition", "map"]), "deployment")
    return [deploy]


def _mechanism(A: Analysis) -> list:
    per, mech = A.mech
    if mech is None:
        return ["no risk condition"]
    A.write(per.set_index(["condition", "seed"]), "mechanism_per_seed")
    A.write(mech.set_index("condition"), "mechanism")
    return [mech]


def _answer(A: Analysis) -> list:
    return [answer.write(A.figures, A.protocol.answer(A))]


def _fig4(A: Analysis) -> list:
    fig = plots.collision_speed_histograms(A.collisions, A.conditions)
    plots.save(fig, A.figures, "fig4_collision_speed", close=False)
    return [fig]


def _speed_bins(A: Analysis) -> list:
    rates = metrics.speed_bin_rates(A.steps, A.R.speed_bins)
    A.write(rates.set_index(["condition", "seed", "bin"]), "study_speed_bins")
    fig = plots.speed_bin_rates(rates, A.conditions)
    plots.save(fig, A.figures, "fig_speed_bins", close=False)
    return [fig]


def _learning_curves(A: Analysis) -> list:
    fig = plots.learning_curves(A.episodes, A.conditions, A.study.run.total_steps)
    plots.save(fig, A.figures, "learning_curves", close=False)
    return [fig]


def _examples(A: Analysis) -> list:
    out = []
    home = examples.examples_home(A.P, A.overrides, A.runs)  # an experiment's own, never the profile's committed ones
    if A.built:
        examples.save_examples(examples.select_examples(A.runs, A.treatment, A.study.seed), home)
    ex_all = examples.load_examples(home, A.runs)
    out += [f"{rule}: {text}" for rule, text in examples.RULES.items()]
    if "fig5" in ex_all:
        rec = ex_all["fig5"]
        n = len(rec["signal"])
        rec["scored"] = logs.recording_scored(rec, A.study.run.risk_every)  # held values carry no mark
        frames = np.flatnonzero(rec["scored"])
        marks = sorted({int(frames[np.abs(frames - m).argmin()]) for m in np.linspace(max(0, n - 40), n - 1, 4)})
        fig = plots.variance_episode(rec, marks, "mc_dropout")
        fig.text(0.01, 0.005, "Rule: " + rec["rule"], fontsize=6, wrap=True)
        plots.save(fig, A.figures, "fig5_variance_episode", close=False)
        out.append(fig)
    if "fig6" in ex_all:
        ex = ex_all["fig6"]
        fig = plots.variance_states([{"image": im, "variance": float(v), "label": lab}
                                     for im, v, lab in zip(ex["images"], ex["signal"], ex["labels"])])
        fig.text(0.01, 0.005, "Rule: " + ex["rule"], fontsize=6, wrap=True)
        plots.save(fig, A.figures, "fig6_variance_states", close=False)
        out.append(fig)
    animations = []
    for c in A.conditions:
        ex = ex_all.get(f"animation_{c}")
        if ex is None:
            out.append(f"{c}: no recorded collision episode")
            continue
        animations.append(animation.episode_animation(
            ex, A.figures / "animations" / f"{c}.gif",
            f"{c}, seed {ex['seed']}, episode {ex['episode']} ({ex['map']}): impact at {float(ex['speed'][-1]):.1f} m/s"))
    out.append(f"{len(animations)} animations under {A.figures / 'animations'}")
    return out


def _ledger(A: Analysis) -> list:
    rows = A.ledger
    ledger.write(rows, A.figures)
    return [pd.DataFrame(rows)[["claim", "ours", "verdict"]]]


def _claims_changed(A: Analysis) -> list:
    """A row per claim of the first study whose verdict this analysis changes."""
    first = ROOT / "results" / "v1" / "figures" / "claims.csv"
    changed = ledger.changes(pd.DataFrame(A.ledger), pd.read_csv(first)) if first.exists() else pd.DataFrame()
    A.write(changed.set_index("claim") if len(changed) else pd.DataFrame({"claim": []}).set_index("claim"), "claims_changed")
    return [changed]


def _cost(A: Analysis) -> list:
    cost = metrics.cost(A.run_manifests)
    A.write(cost, "study_cost")
    return [cost]


def _manifest(A: Analysis) -> list:
    study, P = A.study, A.P
    inputs = {r.artifact.dir.name: records.verify(records.source(r), r.artifact.key)["content_hash"] for r in A.runs}
    artifacts.write_json(A.figures / "manifest.json", artifacts.manifest(
        "figures", study.model_dump(mode="json"), study.seed, profile=A.profile, inputs=inputs,
        read_from="build" if A.built else "records", tables_read=A.tables_read,
        scale=(f"{A.profile} profile: {metrics.seeds_phrase([len(study.seeds_of(c)) for c in study.conditions])} x "
               f"{study.run.total_steps:,} {study.algo.name.upper()} steps per condition"
               if P.publish else f"{A.profile} profile (tiny scale, not for conclusions)")))
    return [f"{len(inputs)} runs read; manifest {A.figures / 'manifest.json'}"]


SECTIONS: dict[str, Section] = {s.name: s for s in (
    Section("flatness", "Is training long enough?",
            "Criterion (fixed in the parameters): over the last `results.flat_window` of training the baseline's distance per "
            "episode changes, by a least-squares line through its episodes, by at most `results.flat_tolerance` of its mean "
            "there (mean over the baseline's seeds).", _flatness),
    Section("learned", "Did every run learn to drive?",
            "The project's bar (as in 05): mean distance per episode in the last tenth of training at least 3x a uniformly "
            "random policy's on the same maps. Every run is listed; none is dropped.", _learned),
    Section("per_seed", "Per-seed metrics",
            "Windows: `all` (all of training, the primary window), `after_warmup` (after `learning_starts`), "
            "`common_distance` (every run cut at the same driven distance).", _per_seed),
    Section("comparisons", "Comparisons: every condition against the baseline and against its information-free control",
            "Paired over seeds (seed k of every condition shares its warm-up actions, traffic and starts): the relative change "
            "with its bootstrap CI, the exact paired permutation test, the probability of improvement "
            "(`uarl.analysis.effects`).", _comparisons),
    Section("headline", "Headline table: one row per condition",
            "Every metric (mean over seeds with its 95% bootstrap CI; IQM with its CI), and mean collision speed and damage per "
            "km against `baseline` and against the `constant` of the same `l_risk`.", _headline),
    Section("primary", "The primary comparison (fixed before the runs)",
            "`results.primary_treatment` against `results.primary_controls`, mean collision speed, all of training.", _primary),
    Section("dose_model", "The speed penalty's dose-response as a fitted model",
            "`log damage = a + b log x` over every seed of the dose conditions (`uarl.analysis.dose.dose_model`), each signal's "
            "residual against it; the fit checks beside it are post hoc (added after the second edition's results).",
            _dose_model),
    Section("tradeoff", "The trade-off figure",
            "Collision damage per km against distance per episode and mean speed: one dot per seed, markers at the "
            "condition's mean over seeds with 95% bootstrap CIs, the dashed line the pure speed penalty's dose-response "
            "(through its conditions' means, in order of x). A risk signal helps only where its condition sits below that "
            "line.", _tradeoff),
    Section("frontier", "Below the speed penalty's curve?",
            "The figure's question as numbers: for every risk signal, its mean point against the piecewise-linear curve "
            "through the pure speed penalty's mean points (baseline and the `constant` doses). The residual is the signal "
            "condition's damage per km (or mean collision speed) minus the curve's at the same mean speed (or distance per "
            "episode): negative means below the curve, i.e. less damage than slowing down alone buys at that speed. Paired "
            "bootstrap over seeds (every condition resampled with the same seeds); no extrapolation.", _frontier),
    Section("protocol_state", "The pre-registered protocol",
            "The analysis is the registered one only if these parameters render to the committed protocol "
            "(`figures/prereg.md`; `uarl.analysis.prereg`).", _protocol_state),
    Section("secondary", "The secondary family",
            "The protocol's secondary pairs, each a paired t-test on the conservative interval, adjusted by Holm.", _secondary),
    Section("positive_control", "The positive control",
            "Every condition with role `positive_control` against the fitted dose-response: the instrument must detect it.",
            _positive_control),
    Section("on_policy_dose", "The doses on the agents' own states",
            "Each penalty's mean g and risk cost per km on the states its own agents visited.", _on_policy_dose),
    Section("deployment", "Deployment: the final policies",
            "Deterministic, on the fixed evaluation episodes, per seed and map, with the competence gate per run (none "
            "dropped).", _deployment),
    Section("mechanism", "The mechanism: what g carries beyond speed",
            "The share of g's variance within speed deciles and its AUROC for a collision within k steps, within speed strata.",
            _mechanism),
    Section("answer", "The answer",
            "`answer.md`, written once: what the protocol asks for (`uarl.analysis.answer`).", _answer),
    Section("fig4", "Fig. 4: collision speed per condition (same bins and axes)", "", _fig4),
    Section("speed_bins", "Collision rate at matched speed", "", _speed_bins),
    Section("learning_curves", "Learning curves (task reward and distance: comparable across conditions)", "", _learning_curves),
    Section("examples", "Figs. 5 and 6 and one training episode per condition, chosen by stated rules",
            "The examples are selected from the runs' recordings when the runs are built here and committed under "
            "`results/<profile>/examples/`; `make figures` reads them back (each checked to come from a run of this study).",
            _examples),
    Section("ledger", "The claims ledger",
            "Every claim of the paper, this study's number, a verdict and the artifact it comes from "
            "(`uarl.analysis.ledger`).", _ledger),
    Section("claims_changed", "What this analysis changes in the first study's ledger",
            "A row per claim of the first study (`results/v1/figures/claims.csv`) whose verdict differs here.", _claims_changed),
    Section("cost", "What the runs cost, and where they ran (from their manifests)", "", _cost),
    Section("manifest", "Manifest of the figures",
            "The whole validated study, the identity of every run read (its key and content hash) and whether it was read "
            "from the build or from its record.", _manifest),
)}
"""Every analysis a protocol can declare, by name."""

# --------------------------------------------------------------------------------------
# The claims of the study's runs
# --------------------------------------------------------------------------------------
def _exploratory_headline(A: Analysis) -> list[dict]:
    return ledger.headline_claims(A.comp, A.treatment, A.constant, "figures/study_comparisons.csv")


def _exploratory_frontier(A: Analysis) -> list[dict]:
    return [ledger.frontier_claim(A.front, A.treatment, "figures/study_frontier.csv",
                                  next((c.name for c in A.study.conditions if c.kind == "placebo"), None))]


def _speed_share(A: Analysis) -> list[dict]:
    return [ledger.speed_share_claim(A.collisions, A.treatment, A.ref, "collisions.csv of the runs", A.R.n_boot, A.study.seed)]


def _variance_rise(A: Analysis) -> list[dict]:
    return [ledger.variance_rise_claim(A.steps, A.treatment, "steps.parquet of the runs", n_boot=A.R.n_boot, seed=A.study.seed)]


def _low_variance(A: Analysis) -> list[dict]:
    try:
        pol, read = stages.published_table(A.study, A.P, "06_policy_signals", "risk_signal_policies.csv")
        A.tables_read.append(read)
    except artifacts.ArtifactError as e:
        print(f"policy signals left out: {e}")
        pol = None
    return [ledger.low_variance_claim(A.steps, A.treatment, pol, "steps.parquet; figures/risk_signal_policies.csv")]


def _registered_headline(A: Analysis) -> list[dict]:
    by_control = {p["control"]: p for p in A.primaries}
    k_vs_b = (effects.primary(A.per_seed, A.constant, A.ref, A.study.prereg, n_boot=A.R.n_boot, seed=A.study.seed)
              if A.constant else None)
    return ledger.registered_headline_claims(by_control.get(A.constant), by_control.get(A.ref), k_vs_b,
                                             "figures/study_per_seed.csv")


def _frontier_model(A: Analysis) -> list[dict]:
    pc = A.positive_control[0]
    detected = bool(pc["detected"].any()) if len(pc) and "detected" in pc else None
    fit = A.fit_check
    fit_row = fit.set_index("condition").loc[A.constant] if A.constant in set(fit["condition"]) else None
    adj_row = next((a for a in A.adjusted if a["treatment"] == A.treatment), None)
    return [ledger.frontier_model_claim(A.model, A.front, A.treatment, detected,
                                        "figures/dose_model.csv; figures/study_frontier.csv; figures/dose_model_fit.csv",
                                        {"control": A.constant, "fit": fit_row, "adjusted": adj_row})]


def _relative_bins(A: Analysis) -> list[dict]:
    return [ledger.relative_bins_claim(A.collisions, A.treatment, A.ref, A.constant, "collisions.csv of the runs")]


def _variance_rise_at_gap(A: Analysis) -> list[dict]:
    return [ledger.variance_rise_at_gap_claim(A.steps, A.treatment, "steps.parquet of the runs", n_boot=A.R.n_boot,
                                              seed=A.study.seed)]


def _low_variance_share(A: Analysis) -> list[dict]:
    return [ledger.low_variance_share_claim(A.steps, A.treatment, "steps.parquet of the runs")]


CLAIMS: dict[str, Callable[[Analysis], list[dict]]] = {
    "headline": _exploratory_headline, "frontier": _exploratory_frontier, "speed_share": _speed_share,
    "variance_rise": _variance_rise, "low_variance": _low_variance,
    "registered_headline": _registered_headline, "frontier_model": _frontier_model, "relative_bins": _relative_bins,
    "variance_rise_at_gap": _variance_rise_at_gap, "low_variance_share": _low_variance_share,
}
"""Every claim of the study's runs a protocol can hold, by name (each a list of ledger rows)."""
