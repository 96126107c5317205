# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: Python (uarl)
#     language: python
#     name: uarl
# ---

# %% [markdown]
# # 07 · Results: collision speed, headline table, risk figures
#
# Paper §IV-B. Reads the logs of exactly the runs the parameters name (no training, no
# leftovers of other settings): Fig. 4 (collision speed per condition), the headline
# table (the paper: 2.092 -> 1.932 m/s, -7.64%) with bootstrap 95% intervals that resample
# whole seeds, every condition against `results.compare_to`, Figs. 5 and 6 (the risk
# signal along an episode and in single states), and learning curves.

# %% tags=["parameters"]
profile = "smoke"
overrides = {}

# %%
import numpy as np

from uarl import artifacts, pipeline, plots, rl, stats
from uarl.sim import pixels_of_others

S = pipeline.Stages(profile, overrides)  # the validated study and its artifacts, by stage
study, P = S.study, S.P
dataset, il, calib, runs = S.dataset, S.il, S.calib, S.runs
episodes, collisions = rl.load_logs(runs)  # exactly these runs, each verified
conditions = [c.name for c in study.conditions]
ref = study.results.compare_to
print(f"{len(episodes):,} episodes and {len(collisions):,} collisions from {len(runs)} runs: "
      + ", ".join(f"{c} x {len(study.run.seeds)} seeds" for c in conditions))

# %% [markdown]
# ## Fig. 4: collision speed

# %%
fig = plots.collision_speed_histograms(collisions, conditions)
plots.save(fig, P.figures, "fig4_collision_speed", close=False)

# %% [markdown]
# ## Headline table

# %%
table = stats.headline_table(episodes, collisions, conditions)
for c in conditions:
    ci = stats.seed_bootstrap_relative_change(collisions, c, ref, n_boot=study.results.n_boot, seed=study.seed)
    table.loc[c, [f"change_vs_{ref}", "ci95_low", "ci95_high"]] = [ci["relative_change"], ci["ci_low"], ci["ci_high"]]
table.loc[ref, [f"change_vs_{ref}", "ci95_low", "ci95_high"]] = np.nan
table.index.name = "condition"
artifacts.write_table(table, P.figures, "headline")
table

# %%
for c in conditions:
    if c == ref:
        continue
    r = table.loc[c]
    excludes = np.isfinite(r.ci95_low) and (r.ci95_low > 0 or r.ci95_high < 0)
    print(f"mean collision speed, {c} vs {ref}: {r[f'change_vs_{ref}']:+.2%}, 95% seed-bootstrap CI [{r.ci95_low:+.2%}, {r.ci95_high:+.2%}] -> "
          + ("the interval EXCLUDES zero." if excludes else "the interval does NOT exclude zero.")
          + " (paper: -7.64%; no placebo control in this table: see the controlled study)")

# %% [markdown]
# ## Learning curves

# %%
fig = plots.learning_curves(episodes, conditions)
plots.save(fig, P.figures, "learning_curves", close=False)

# %% [markdown]
# ## Fig. 5 and Fig. 6: the risk signal in the runs of the first condition with an image-based estimator
# Rules: Fig. 5 shows the longest recorded episode that ends at a parked car (else at any
# collision, else any); its marked frames are evenly spaced over the last 40 frames.
# Fig. 6 shows the lowest-signal state with no other car in view near the lane centre,
# and the final states of the three recorded collisions with the highest signal.

# %%
risky = [c for c in study.conditions if c.risk is not None and c.risk.estimator not in ("constant", "shuffled", "oracle")]
recs = []
if risky:
    for r in runs:
        if r.condition.name == risky[0].name:
            recs += rl.load_recordings(r.artifact.dir)
if recs:
    obstacle = [r for r in recs if r["termination"] == "collision" and r["hit"] == "obstacle"]
    crashes = [r for r in recs if r["termination"] == "collision"]
    rec = max(obstacle or crashes or recs, key=lambda r: len(r["signal"]))
    n = len(rec["signal"])
    marks = sorted(set(np.linspace(max(0, n - 40), n - 1, 4).astype(int).tolist()))
    fig = plots.variance_episode(rec, marks, risky[0].risk.estimator)
    plots.save(fig, P.figures, "fig5_variance_episode", close=False)
    frames = [(r, i) for r in recs for i in range(len(r["signal"]))]
    calm = [(r, i) for r, i in frames if pixels_of_others(r["images"][i]) == 0 and abs(r["lateral_offset"][i]) < 1.0]
    low_r, low_i = min(calm or frames, key=lambda x: x[0]["signal"][x[1]])
    states = [{"image": low_r["images"][low_i], "variance": float(low_r["signal"][low_i]), "label": "normal driving (low risk)"}]
    for r in sorted(crashes or recs, key=lambda r: -r["signal"][-1])[:3]:
        states.append({"image": r["images"][-1], "variance": float(r["signal"][-1]),
                       "label": f"at {r['termination']}" + (f" ({r['hit']})" if r["hit"] else "")})
    fig = plots.variance_states(states)
    plots.save(fig, P.figures, "fig6_variance_states", close=False)
else:
    print("no condition with an image-based risk estimator: Figs. 5 and 6 need one")

# %% [markdown]
# ## Manifest of the figures
# What produced this folder: the whole validated study, the identity of every artifact
# read, and the code version.

# %%
inputs = {"dataset": dataset.content_hash, "imitation": il.content_hash, **{r.artifact.dir.name: r.artifact.content_hash for r in runs}}
for a in (pipeline.mc_evaluation(study, P, dataset, il), calib, pipeline.risk_study(study, P, dataset, il, calib),
          pipeline.policy_signals(study, P, il, calib, runs)):
    if a.is_valid():
        inputs[a.dir.name] = a.content_hash
artifacts.write_json(P.figures / "manifest.json", artifacts.manifest(
    "figures", study.model_dump(mode="json"), study.seed, profile=profile, inputs=inputs,
    scale=(f"paper profile: {len(study.run.seeds)} seeds x {study.run.total_steps:,} DDPG steps per condition"
           if profile == "paper" else f"{profile} profile (tiny scale, not for conclusions)")))
