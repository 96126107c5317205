# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     notebook_metadata_filter: kernelspec,jupytext,-jupytext.text_representation
#   kernelspec:
#     display_name: Python (uarl)
#     language: python
#     name: uarl
# ---

# %% [markdown]
# # 07 · Results: the controlled study
#
# Paper §IV-B, with the controls the paper did not run. Does penalising speed where the IL
# network is uncertain make training collisions slower than **a speed penalty that carries
# no information** (`constant`: the same `l_risk`, g fixed at the calibrated mean of the
# uncertainty-aware g)? The pure speed penalty's dose-response (`constant` at several
# `l_risk`, the baseline at 0) maps what slowing down alone buys; `untrained` (the variance
# of a random network, rescaled) is an architecture-only control; `oracle` (privileged time to
# collision) a positive control.
#
# Reads only the runs' logs (from `build/` or from their committed records under
# `results/<profile>/runs/`): `make figures` rebuilds every number here without training.
# Statistics on per-seed values (seed k of every condition shares its warm-up actions,
# traffic and starts): IQM with bootstrap 95% CIs over seeds, paired differences with
# bootstrap CIs, exact paired permutation tests, probability of improvement (`uarl.analysis.study`).
# The primary comparison was fixed in the parameters before the runs
# (`results.primary_treatment` vs `results.primary_controls`, mean collision speed, all of
# training).

# %% tags=["parameters"]
profile = "smoke"
overrides = {}

# %%
import numpy as np
import pandas as pd

from uarl import artifacts, records, stages
from uarl.paths import ROOT
from uarl.analysis import claims
from uarl.rl import logs
from uarl.analysis import plots
from uarl.analysis import animation
from uarl.rl import competence
from uarl.analysis import study as st
from uarl.analysis import edition as ed
from uarl.analysis import prereg
from uarl.analysis import answer as answer_md

S = stages.Stages(profile, overrides)  # the validated study
study, P = S.study, S.P
R = study.results
# each run from its build folder or its committed record, verified; a second edition in progress: the
# runs finished so far (an interim view: every verdict below says how many of its pre-registered seeds it has)
registered_protocol = R.protocol == "registered"  # the pre-registered analyses too (results.protocol)
runs = S.finished_runs if registered_protocol else S.analysis_runs
episodes, collisions = logs.load_logs(runs)
run_manifests = [artifacts.read_json(records.source(r) / "manifest.json") for r in runs]
steps = logs.load_steps(runs)
conditions = [c.name for c in study.conditions]
ref = R.compare_to
built = all(r.artifact.is_valid() for r in runs)
print(f"{len(runs)} runs ({len(conditions)} conditions x {len(study.run.seeds)} seeds, {study.run.total_steps:,} steps each), "
      f"{len(episodes):,} episodes, {len(collisions):,} collisions, {len(steps):,} steps; "
      + ("every run built here" if built else "read from the committed records"))

# %% [markdown]
# ## Is training long enough?
# Criterion (fixed in the parameters): over the last `results.flat_window` of training the
# baseline's distance per episode changes, by a least-squares line through its episodes, by
# at most `results.flat_tolerance` of its mean there (mean over the baseline's seeds).

# %%
flat = st.flatness(episodes[episodes["condition"] == ref], study.run.total_steps, R.flat_window)
artifacts.write_table(flat.set_index(["condition", "seed"]), P.figures, "study_flatness")
change = flat["relative_change"].mean()
print(f"{ref}: fitted change over the last {R.flat_window:.0%} of training {change:+.1%} of its mean "
      f"(seeds: {', '.join(f'{v:+.0%}' for v in flat['relative_change'])}) -> "
      + ("flat" if abs(change) <= R.flat_tolerance else f"NOT flat (tolerance {R.flat_tolerance:.0%})"))
flat

# %% [markdown]
# ## Did every run learn to drive?
# The project's bar (as in 05): mean distance per episode in the last tenth of training at
# least 3x a uniformly random policy's on the same maps. Every run is listed; none is dropped.

# %%
random_ref = competence.random_policy_distance(list(study.env.train_maps), study.run.random_episodes_per_map, study.seed,
                                       study.env.image_size, **study.env.env_kwargs(study.run.duration))
learned = st.learned_check(episodes, random_ref, study.run.total_steps)
artifacts.write_table(learned.set_index(["condition", "seed"]), P.figures, "study_learned")
failed = learned[~learned["learned_to_drive"]]
print(f"random policy: {random_ref['distance'].mean():.1f} m per episode; {int(learned['learned_to_drive'].sum())} of "
      f"{len(learned)} runs learned to drive (ratio {learned['ratio_to_random'].min():.2f}-{learned['ratio_to_random'].max():.2f})"
      + ("" if failed.empty else "; FAILED: " + ", ".join(f"{r.condition} seed {r.seed} ({r.ratio_to_random:.2f})"
                                                         for r in failed.itertuples())))
learned.pivot(index="seed", columns="condition", values="ratio_to_random").round(2)

# %% [markdown]
# ## Per-seed metrics
# Windows: `all` (all of training, the primary window), `after_warmup` (after
# `learning_starts`), `common_distance` (every run cut at the same driven distance).

# %%
per_seed = st.per_seed_metrics(steps, study.algo.learning_starts)
artifacts.write_table(per_seed.set_index(["condition", "seed", "window"]), P.figures, "study_per_seed")
print(f"common driven distance: {per_seed.attrs['common_distance_km']:.2f} km per run")
summary = st.summary(per_seed, "all", R.n_boot, study.seed)

# %% [markdown]
# ## Comparisons: every condition against the baseline and against its information-free control

# %%
matched = {c.name: st.matched_constant(study.conditions, c.name) for c in study.conditions}  # the constant of each l_risk
pairs = []
for c in study.conditions:
    if c.name != ref:
        pairs.append((c.name, ref))
    if matched[c.name] and c.risk is not None and c.risk.estimator != "constant":
        pairs.append((c.name, matched[c.name]))
comp = pd.concat([st.comparisons(per_seed, pairs, w, R.n_boot, study.seed) for w in st.WINDOWS], ignore_index=True)
artifacts.write_table(comp.set_index(["treatment", "control", "window", "metric"]), P.figures, "study_comparisons")
key_metrics = ["mean_collision_speed", "damage_per_km", "collisions_per_km", "distance_per_episode", "mean_speed"]
comp[(comp["window"] == "all") & comp["metric"].isin(key_metrics)][
    ["treatment", "control", "metric", "pairs", "mean_control", "mean_treatment", "relative_change", "relative_ci_low",
     "relative_ci_high", "p_permutation", "prob_improvement"]].round(4)

# %% [markdown]
# ## Headline table: one row per condition
# Every metric (mean over seeds with its 95% bootstrap CI; IQM with its CI), and mean collision speed and
# damage per km against `baseline` and against the `constant` of the same `l_risk`.

# %%
headline = st.headline(summary, comp, study.conditions, ref)
artifacts.write_table(headline, P.figures, "headline")
headline.T

# %% [markdown]
# ## The primary comparison (fixed before the runs)

# %%
primary = st.primary_lines(comp, R.primary_treatment, R.primary_controls)
print("\n".join(primary) if primary else "no primary comparison declared (results.primary_treatment)")

# %% [markdown]
# ## The trade-off figure
# Collision damage per km against distance per episode and mean speed: one dot per seed,
# markers at the condition's mean over seeds with 95% bootstrap CIs, the dashed line the pure
# speed penalty's dose-response (through its conditions' means, in order of x). A risk
# signal helps only where its condition sits below that line.

# %%
dose = st.dose_response(study.conditions)
signals = [c.name for c in study.conditions if c.risk is not None and c.risk.estimator != "constant"]
model = None
if registered_protocol:  # the speed penalty's dose-response as a fitted model too (uarl.analysis.edition.dose_model)
    model = pd.concat([ed.dose_model(per_seed, signals, dose, x, "damage_per_km", n_boot=min(R.n_boot, 2000), seed=study.seed)
                       for x in ("mean_speed", "distance_per_episode")], ignore_index=True)
    artifacts.write_table(model.set_index(["treatment", "x", "y"]), P.figures, "dose_model")
    # Post hoc (added after the second edition's results, not pre-registered): does the power law fit its own
    # dose runs, and each signal against the constant of its l_risk moved along the fitted slope only
    fit_check = ed.dose_fit_check(per_seed, dose)
    artifacts.write_table(fit_check.set_index("condition"), P.figures, "dose_model_fit")
    slope = pd.to_numeric(model.loc[model["x"] == "mean_speed", "b"], errors="coerce").dropna() if "b" in model else []
    adjusted = [ed.speed_adjusted(per_seed, t, matched[t], float(slope.iloc[0])) for t in signals if len(slope) and matched[t]]
    artifacts.write_table(pd.DataFrame(adjusted, columns=["treatment", "control", "x", "y", "window", "b", "pairs", "speed_ratio",
                                                          "change", "t_low", "t_high"]).set_index("treatment"),
                          P.figures, "dose_model_adjusted")
fig = plots.tradeoff(per_seed[per_seed["window"] == "all"], summary, dose, conditions,
                     model=None if model is None else model[model["x"] == "mean_speed"])
plots.save(fig, P.figures, "fig_tradeoff", close=False)

# %% [markdown]
# ## Below the speed penalty's curve?
# The figure's question as numbers: for every risk signal, its mean point against the
# piecewise-linear curve through the pure speed penalty's mean points (baseline and the
# `constant` doses). The residual is the signal condition's damage per km (or mean collision
# speed) minus the curve's at the same mean speed (or distance per episode): negative means
# below the curve, i.e. less damage than slowing down alone buys at that speed. Paired
# bootstrap over seeds (every condition resampled with the same seeds); no extrapolation.

# %%
front = pd.concat([st.frontier(per_seed, signals, dose, w, n_boot=R.n_boot, seed=study.seed) for w in st.WINDOWS],
                  ignore_index=True)
artifacts.write_table(front.set_index(["treatment", "x", "y", "window"]), P.figures, "study_frontier")
by_name = {c.name: c for c in study.conditions}
others = ([c for c in signals if c != R.primary_treatment and by_name[c].l_risk == by_name[R.primary_treatment].l_risk]
          if R.primary_treatment else [])
answer = st.answer(comp, front, R.primary_treatment, R.primary_controls, others)
registered_answer = None  # the pre-registered answer, below, where the protocol asks for it
print(answer)
front[front["window"] == "all"][["treatment", "x", "y", "curve", "seeds", "x_treatment", "y_treatment", "y_curve",
                                 "relative_residual", "relative_ci_low", "relative_ci_high", "p_below"]].round(3)

# %% [markdown]
# ## The pre-registered answer (`results.protocol: registered`)
# What the pre-registration (`figures/prereg.md`) fixes, computed in `uarl.analysis.edition`: the primary
# pair's superiority (the conservative interval: t union BCa) and equivalence (TOST at the margin) with
# the resolution these seeds give; the positive control against the fitted dose-response; the
# secondary family with Holm; the doses on the agents' own states; the final policies at deployment
# with the competence gate; and what g carries beyond speed (the mechanism). `answer.md` holds
# all of it (written once, below, by what the protocol asks: `uarl.analysis.answer`).

# %%
if registered_protocol:
    # the analysis is the registered one only if these parameters render to the committed protocol
    prereg_state, registered = prereg.protocol_state(study, P, profile, run_manifests)
    print(f"protocol: {prereg_state}")
    primaries = [ed.primary(per_seed, R.primary_treatment, c, study.prereg, n_boot=R.n_boot, seed=study.seed)
                 for c in R.primary_controls] if R.primary_treatment else []
    second = ed.secondary(per_seed, study.prereg.secondary, alpha=study.prereg.alpha, n_boot=R.n_boot, seed=study.seed)
    artifacts.write_table(second.set_index("pair") if len(second) else pd.DataFrame({"pair": []}).set_index("pair"),
                          P.figures, "secondary")
    pc, pc_lines = ed.positive_control(per_seed, study.conditions, model, front, matched, study.prereg, R.n_boot, study.seed)
    artifacts.write_table(pc.set_index("condition") if len(pc) else pd.DataFrame({"condition": []}).set_index("condition"),
                          P.figures, "positive_control")
    doses = ed.on_policy_dose(steps, study.algo.learning_starts)
    artifacts.write_table(doses.set_index(["condition", "seed"]), P.figures, "on_policy_dose")
    evals = logs.load_evaluations(runs)
    deploy = per_run_deploy = None
    if evals is not None:
        per_run_deploy, deploy = ed.deployment(evals, study.env.train_maps, study.prereg.competence_gate)
        artifacts.write_table(per_run_deploy.set_index(["condition", "seed", "map"]), P.figures, "deployment_per_seed")
        artifacts.write_table(deploy.set_index(["condition", "map"]), P.figures, "deployment")
    mech_seed = ed.mechanism(steps, [c for c in study.conditions if c.risk is not None], R.mechanism_k)
    mech = ed.mechanism_summary(mech_seed) if len(mech_seed) else None
    if mech is not None:
        artifacts.write_table(mech_seed.set_index(["condition", "seed"]), P.figures, "mechanism_per_seed")
        artifacts.write_table(mech.set_index("condition"), P.figures, "mechanism")
    interp = [t for t in answer.splitlines() if t.startswith("collision damage per km of")]
    registered_answer = ed.answer(study=study, primaries=primaries, model=model, pc_lines=pc_lines, second=second,
                                  doses=doses, deploy=deploy, per_run_deploy=per_run_deploy, mech=mech,
                                  prereg_state=prereg_state, interp_lines=interp, planned=prereg.planned_seeds(study),
                                  fit_lines=ed.fit_check_lines(fit_check, adjusted))
    with artifacts.atomic_path(P.figures / "positive_control.md") as tmp:
        tmp.write_text("# Positive control (written by notebooks/07_results.py)\n\n" + "\n".join(f"- {t}" for t in pc_lines or
                       ["no condition with role positive_control"]) + "\n")

# %%
# answer.md, once: what the protocol asks for (uarl.analysis.answer)
print(answer_md.write(P.figures, R.protocol, answer, registered_answer))

# %% [markdown]
# ## Fig. 4: collision speed per condition (same bins and axes)

# %%
fig = plots.collision_speed_histograms(collisions, conditions)
plots.save(fig, P.figures, "fig4_collision_speed", close=False)

# %% [markdown]
# ## Collision rate at matched speed

# %%
rates = st.speed_bin_rates(steps, R.speed_bins)
artifacts.write_table(rates.set_index(["condition", "seed", "bin"]), P.figures, "study_speed_bins")
fig = plots.speed_bin_rates(rates, conditions)
plots.save(fig, P.figures, "fig_speed_bins", close=False)

# %% [markdown]
# ## Learning curves (task reward and distance: comparable across conditions)

# %%
fig = plots.learning_curves(episodes, conditions, study.run.total_steps)
plots.save(fig, P.figures, "learning_curves", close=False)

# %% [markdown]
# ## Figs. 5 and 6 and one training episode per condition, chosen by stated rules
# The examples are selected from the runs' recordings when the runs are built here and
# committed under `results/<profile>/examples/`; `make figures` reads them back (each
# checked to come from a run of this study).

# %%
examples_dir = st.examples_home(P, overrides, runs)  # an experiment's own, never the profile's committed ones
treatment = R.primary_treatment or next((c.name for c in study.conditions if c.kind == "treatment"), None)
if built:
    st.save_examples(st.select_examples(runs, treatment, study.seed), examples_dir)
examples = st.load_examples(examples_dir, runs)
for rule, text in st.RULES.items():
    print(f"{rule}: {text}")

# %%
if "fig5" in examples:
    rec = examples["fig5"]
    n = len(rec["signal"])
    rec["scored"] = logs.recording_scored(rec, study.run.risk_every)  # held values carry no mark
    frames = np.flatnonzero(rec["scored"])
    marks = sorted({int(frames[np.abs(frames - m).argmin()]) for m in np.linspace(max(0, n - 40), n - 1, 4)})
    fig = plots.variance_episode(rec, marks, "mc_dropout")
    fig.text(0.01, 0.005, "Rule: " + rec["rule"], fontsize=6, wrap=True)
    plots.save(fig, P.figures, "fig5_variance_episode", close=False)
if "fig6" in examples:
    ex = examples["fig6"]
    fig = plots.variance_states([{"image": im, "variance": float(v), "label": lab}
                                 for im, v, lab in zip(ex["images"], ex["signal"], ex["labels"])])
    fig.text(0.01, 0.005, "Rule: " + ex["rule"], fontsize=6, wrap=True)
    plots.save(fig, P.figures, "fig6_variance_states", close=False)
animations = []
for c in conditions:
    ex = examples.get(f"animation_{c}")
    if ex is None:
        print(f"{c}: no recorded collision episode")
        continue
    path = animation.episode_animation(ex, P.figures / "animations" / f"{c}.gif",
                                   f"{c}, seed {ex['seed']}, episode {ex['episode']} ({ex['map']}): impact at "
                                   f"{float(ex['speed'][-1]):.1f} m/s")
    animations.append(path)
print(f"{len(animations)} animations under {P.figures / 'animations'}")

# %% [markdown]
# ## The claims ledger

# %%
F = P.figures
ledger, tables_read = [], []
imbalance = claims.imbalance_by_construction_claim if registered_protocol else claims.imbalance_claim
for nb, name, fn in (("03_mc_dropout", "table1_mc_dropout.csv", lambda t, s: claims.table1_claims(t, s)),
                     ("02_imitation", "il_metrics.csv", lambda t, s: claims.il_claims(t, s)),
                     ("01_data", "data_counts.csv", lambda t, s: [imbalance(t, s)])):
    try:  # only a table published with this study's parameters (its notebook's manifest, verified)
        table, read = stages.published_table(study, P, nb, name)
    except artifacts.ArtifactError as e:
        print(f"claims from {name} left out: {e}")
        continue
    ledger += fn(table, f"figures/{name}")
    tables_read.append(read)
constant = st.matched_constant(study.conditions, treatment) if treatment else None
if treatment and registered_protocol:  # the registered ledger: pre-registered tests, its corrections of the first study
    by_control = {p["control"]: p for p in primaries}
    k_vs_b = ed.primary(per_seed, constant, ref, study.prereg, n_boot=R.n_boot, seed=study.seed) if constant else None
    detected = bool(pc["detected"].any()) if len(pc) and "detected" in pc else None
    ledger += claims.registered_headline_claims(by_control.get(constant), by_control.get(ref), k_vs_b, "figures/study_per_seed.csv")
    fit_row = fit_check.set_index("condition").loc[constant] if constant in set(fit_check["condition"]) else None
    adj_row = next((a for a in adjusted if a["treatment"] == treatment), None)
    ledger.append(claims.frontier_model_claim(model, front, treatment, detected,
                                            "figures/dose_model.csv; figures/study_frontier.csv; figures/dose_model_fit.csv",
                                            {"control": constant, "fit": fit_row, "adjusted": adj_row}))
    ledger.append(claims.relative_bins_claim(collisions, treatment, ref, constant, "collisions.csv of the runs"))
    ledger.append(claims.variance_rise_at_gap_claim(steps, treatment, "steps.parquet of the runs", n_boot=R.n_boot, seed=study.seed))
    ledger.append(claims.low_variance_share_claim(steps, treatment, "steps.parquet of the runs"))
elif treatment:
    ledger += claims.headline_claims(comp, treatment, constant, "figures/study_comparisons.csv")
    ledger.append(claims.frontier_claim(front, treatment, "figures/study_frontier.csv",
                                        next((c.name for c in study.conditions if c.kind == "placebo"), None)))
    ledger.append(claims.speed_share_claim(collisions, treatment, ref, "collisions.csv of the runs", R.n_boot, study.seed))
    ledger.append(claims.variance_rise_claim(steps, treatment, "steps.parquet of the runs", n_boot=R.n_boot, seed=study.seed))
    try:
        pol, read = stages.published_table(study, P, "06_policy_signals", "risk_signal_policies.csv")
        tables_read.append(read)
    except artifacts.ArtifactError as e:
        print(f"policy signals left out: {e}")
        pol = None
    ledger.append(claims.low_variance_claim(steps, treatment, pol, "steps.parquet; figures/risk_signal_policies.csv"))
if registered_protocol and treatment:  # interim until the treatment has its pre-registered seeds
    have = int(per_seed.loc[per_seed["condition"] == treatment, "seed"].nunique())
    ledger = claims.mark_interim(ledger, have, len(study.seeds_of(by_name[treatment])))
    if have >= len(study.seeds_of(by_name[treatment])):  # the treatment complete, another condition short: said too
        ledger = claims.mark_short(ledger, per_seed.groupby("condition")["seed"].nunique().to_dict(),
                                   {c.name: len(study.seeds_of(c)) for c in study.conditions})
    if study.prereg.required and not registered:  # another analysis than the registered one: every verdict says so
        ledger = claims.mark_not_final(ledger, prereg_state)
else:
    ledger = claims.mark_interim(ledger, len(study.run.seeds), 10)  # the protocol's >= 10 paired seeds
claims.write(ledger, F)
if registered_protocol:  # a row per claim of the first study whose verdict this analysis changes
    first = ROOT / "results" / "v1" / "figures" / "claims.csv"
    changed = claims.changes(pd.DataFrame(ledger), pd.read_csv(first)) if first.exists() else pd.DataFrame()
    artifacts.write_table(changed.set_index("claim") if len(changed) else pd.DataFrame({"claim": []}).set_index("claim"),
                          F, "claims_changed")
pd.DataFrame(ledger)[["claim", "ours", "verdict"]]

# %% [markdown]
# ## What the runs cost, and where they ran (from their manifests)

# %%
cost = st.cost(run_manifests)
artifacts.write_table(cost, P.figures, "study_cost")
cost

# %% [markdown]
# ## Manifest of the figures
# The whole validated study, the identity of every run read (its key and content hash) and
# whether it was read from the build or from its record.

# %%
inputs = {r.artifact.dir.name: records.verify(records.source(r), r.artifact.key)["content_hash"] for r in runs}
artifacts.write_json(P.figures / "manifest.json", artifacts.manifest(
    "figures", study.model_dump(mode="json"), study.seed, profile=profile, inputs=inputs, read_from="build" if built else "records",
    tables_read=tables_read,
    scale=(f"{profile} profile: {st.seeds_phrase([len(study.seeds_of(c)) for c in study.conditions])} x "
           f"{study.run.total_steps:,} {study.algo.name.upper()} steps per condition"
           if P.publish else f"{profile} profile (tiny scale, not for conclusions)")))
