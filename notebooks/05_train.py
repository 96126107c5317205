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
# # 05 · Training under every condition of the study
#
# Paper §III-B (MDP, reward with speed-dependent penalty, DDPG, Algorithm 2); the algorithm is the
# profile's `algo.name` (DDPG, the paper's, TD3 or SAC). The
# conditions are data (`conditions:` in the profile): a name, a risk estimator
# (`uarl.risk.estimators`) and `l_risk`; every other parameter is shared:
#
# `R = l_task R_task - l_coll v^2 1[collision] - l_risk v^2 g`, g the estimator's risk
# factor (the paper's: `tanh(sqrt(Var))`, Var the IL network's MC-dropout variance).
#
# Every (condition, seed) run is an artifact keyed by its parameters, the content of what
# its estimator reads and the code; runs are independent processes with a progress bar
# each, resume from their last checkpoint if interrupted, and die with this notebook.
#
# Results are data: every finished run's logs and manifest are copied to its *record*
# (`results/<profile>/runs/<run>/` for a publishing profile, committed; `uarl.records`). A run whose
# record of the same identity is already there is not trained again, unless notebook 06
# drives its final model (`risk_study.policy_conditions` x `policy_seeds`).

# %% tags=["parameters"]
profile = "smoke"
overrides = {}

# %%
import pandas as pd

from uarl import artifacts, records, stages
from uarl.analysis import prereg
from uarl.rl import fanout

S = stages.Stages(profile, overrides)  # the validated study and its artifacts, by stage
study, P = S.study, S.P
prereg_commit = prereg.require(study, P, profile)  # a pre-registered study trains only after its committed protocol
calib, runs = S.run_calib, S.runs  # fails now if an estimator's input artifact is missing or corrupt
todo = records.for_this_kind(records.plan(runs, S.policy_runs), runs)  # what must be trained (here: run.one_kind_per_seed)
pd.DataFrame([{"run": r.artifact.dir.name, "estimator": r.condition.risk.estimator if r.condition.risk else "-",
               "l_risk": r.condition.l_risk, "env_maps": r.env_maps, "steps": study.run.total_steps,
               "built": r.artifact.is_valid(), "recorded": records.is_recorded(r), "to_train": r in todo} for r in runs])

# %% [markdown]
# ## How big is the risk term?
# The paper gives no coefficients. With the calibrated mean g of mc_dropout (03), the risk
# cost at a cruising speed compared with the task reward there:

# %%
if calib is not None and calib.is_valid():
    from uarl.risk.estimators import CALIBRATION

    mean_g = artifacts.read_json(calib.path(CALIBRATION))["mean_g"]
    v, spacing, dt = 8.0, 5.0, 0.2  # m/s, waypoint spacing (m), policy period (s)
    task_per_step = study.reward.l_task * v * dt / spacing
    for c in study.conditions:
        if c.l_risk > 0:
            risk_per_step = c.l_risk * v**2 * mean_g
            print(f"{c.name}: at {v} m/s task reward {task_per_step:.3f}/step, risk cost {risk_per_step:.3f}/step "
                  f"({risk_per_step / task_per_step:.0%}) at the calibrated mean g {mean_g:.4g}")

# %% [markdown]
# ## Train every run (parallel processes, one bar each)

# %%
print(f"{len(todo)} of {len(runs)} runs to train")
# the IL networks and the calibration the runs read, committed beside the records before any run: a
# machine whose simulator rebuilds other data and weights from the same parameters (another CPU kind),
# or a later sitting without this build folder, reads these and reuses the records and goes on training
records.publish_upstream(study, P.records, *[a for n, a in (("imitation", S.il), ("calibration", calib)) if n in S.needs])
# every finished run's logs and manifest -> its record, as soon as the run is complete
fanout.train_and_record(todo, runs, workers=study.run.workers, backend=study.run.backend, address=study.run.ray_address)

# %% [markdown]
# ## What this call trained and what it reused
# One row per run of the study: its record (the committed logs and manifest) and whether this
# call trained it. Whether each run learned to drive, and everything else, is 07's.

# %%
inventory = pd.DataFrame([{"condition": r.condition.name, "seed": r.seed, "run": r.artifact.dir.name,
                           "recorded": records.is_recorded(r), "trained_now": r in todo} for r in runs])
missing = inventory[~inventory["recorded"]]
if not missing.empty:
    raise RuntimeError(f"{len(missing)} runs have no valid record after training: {', '.join(missing['run'])}")
artifacts.write_table(inventory.set_index(["condition", "seed"]), P.figures, "study_runs")
print(f"{int(inventory['trained_now'].sum())} of {len(inventory)} runs trained by this call, the rest reused from their records")
inventory.pivot(index="seed", columns="condition", values="trained_now")
