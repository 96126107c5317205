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
# # 08 · Competence: can the agents drive?
#
# Every policy is driven the same way on the same fixed evaluation episodes (`uarl.rl.competence`:
# episode `e` of every map starts from env seed `900000 + e`, for every policy), on both training
# maps and the held-out map, without exploration noise:
#
# * the IDM/MOBIL **expert** that made the demonstrations (privileged: it reads the simulator);
# * the **IL** network's steering (member 0, dropout off) with a proportional speed controller;
# * a uniformly **random** policy;
# * every trained configuration's **final policies**: the runs of this study that evaluated their
#   final policy (`run.eval_episodes_per_map`), and, for the paper profile, every recorded tuning
#   run (`results/tuning/`: the baseline only, seeds >= 100, on the first study's parameters).
#
# An episode **succeeds** when it ends at the distance (300 m) or the time limit, neither in a collision nor
# off the road, having driven at least 150 m (`uarl.rl.competence.success`; a car that parks until the time
# limit does not succeed): `success_rate` is the share of a policy's episodes that do (`limit_rate`, reaching
# a limit however far the car drove, stays beside it). The goal (`results/tuning/RULE.md` version 2), on each
# training map a success rate of at least 0.8 with off-road at most 0.1, and on the held-out map a success
# rate of at least 0.5.

# %% tags=["parameters"]
profile = "smoke"
overrides = {}

# %%
import pandas as pd
from IPython.display import Image, display

from uarl import artifacts, records, stages
from uarl.rl import competence
from uarl.procedures import deployment, tuning

S = stages.Stages(profile, overrides)  # the validated study and its artifacts, by stage
study, P = S.study, S.P
maps = list(dict.fromkeys([*study.env.train_maps, study.env.heldout_map]))

# %% [markdown]
# ## The reference policies (an artifact, reused while its parameters and the IL weights stay)
# Built where the IL networks are, and committed beside a publishing profile's records
# (`results/<profile>/competence/`), so that `make figures` rebuilds this table on a fresh clone.

# %%
ref = competence.reference_artifact(S)
reference = pd.read_csv(ref.path("episodes.csv"))
competence.summarise(reference)

# %% [markdown]
# ## Trained policies
# The study's runs that evaluated their final policy (from their folder or their record), then the
# tuning runs (paper profile; each configuration pooled over its seeds).

# %%
sources, finished = [], S.finished_runs  # a study in progress: the runs finished so far
for r in finished:
    d = records.source(r)
    if d is not None and (d / "evaluation.csv").exists():
        sources.append((f"{r.condition.name} ({study.algo.name}, this study)", d))
if P.publish and profile == "paper":  # the lead study's competence table holds every tuning configuration
    sources += tuning.evaluation_sources()
trained = competence.run_evaluations(sources)
print(f"{len(sources)} trained runs with an evaluation; {0 if trained is None else trained['policy'].nunique()} configurations")

# %%
episodes = pd.concat([reference.assign(seed=pd.NA), *([] if trained is None else [trained])], ignore_index=True)
table = competence.table(episodes, maps)
artifacts.write_table(table.set_index(["policy", "seeds", "map"]), P.figures, "competence")
competence.plot(table, P.figures / "competence.png")
display(Image(filename=P.figures / "competence.png"))
with pd.option_context("display.width", 200, "display.max_columns", 20):
    print(table.to_string(index=False))

# %% [markdown]
# ## Which trained configurations meet the goal?

# %%
rows = []
for policy, t in table.groupby("policy", sort=False):
    if set(maps) <= set(t["map"]):
        rows.append({"policy": policy, "seeds": int(t["seeds"].iloc[0]), **competence.goal(t, study.env.train_maps, study.env.heldout_map)})
pd.DataFrame(rows)


# %% [markdown]
# ## The deployment gate: the uncertainty as a brake, no training (`uarl.procedures.gate`)
# Each final policy drives the fixed evaluation episodes again: once ungated, where every signal is read on
# its states, then once per signal and share, braking (throttle at its minimum, its steering kept) while the
# signal is above a threshold set on those ungated states, so that every gate fires on the same share
# (`gate.shares`). Signals: the IL network's MC-dropout risk, the speed alone (the placebo), the oracle's
# time-to-collision risk (the positive control) and the Mahalanobis single-pass signal (where the IL dataset is
# here). The policies: this study's finished runs whose final policy can be rebuilt here (the record's
# `policy.pt`, or the build's), in run order, at most `gate.max_policies`. A signal helps only where its damage
# per km lies below the speed gate's at no less distance (right panel: paired by policy, 95% t-intervals).

# %%
gates = deployment.study_gate(S, finished)
if gates is None:
    print("No final policy of this study can be rebuilt here (its records keep no policy.pt): no gate drives.")
    for f in sorted((tuning.TUNING / "gate").glob("*_vs_speed.md")) if P.publish else []:
        print(f"\nThe tuning runs' gates, {f.relative_to(tuning.TUNING.parent.parent)} "
              "(python -m uarl.procedures.deployment):\n" + f.read_text())
        display(Image(filename=f.with_name(f.name.replace("_vs_speed.md", ".png"))))
else:
    n = gates["policy"].nunique()
    deployment.write(gates, P.figures, "gate", title=f"Deployment gates on {profile}'s final policies ({n} policies)")
    display(Image(filename=P.figures / "gate.png"))
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(deployment.pooled(gates).to_string(index=False))
