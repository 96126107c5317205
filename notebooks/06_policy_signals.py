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
# # 06 · Risk signals along the trained policies' own trajectories
#
# Notebook 04 asks whether a signal predicts a collision on trajectories of a random
# policy and of a perturbed expert. The states that matter for the risk term are those the
# DDPG agent itself visits: here every trained run of 05 (final model, with its training
# exploration noise) drives every map (`risk_study.policy_episodes_per_map` episodes each,
# seeded), and the same signals are scored the same way (AUROC and AUPRC with
# episode-cluster bootstrap 95% CIs), pooled over all runs and per condition. Which runs:
# `risk_study.policy_conditions` x `policy_seeds` (every run by default).

# %% tags=["parameters"]
profile = "smoke"
overrides = {}

# %%
import numpy as np
import pandas as pd

from uarl import artifacts, pipeline, records, stages
from uarl.risk import estimators as risk
from uarl.procedures import risk_study as riskstudy

S = stages.Stages(profile, overrides)  # the validated study and its artifacts, by stage
study, P = S.study, S.P
il, calib, runs = S.il, S.calib, S.policy_runs
records.require_built(runs)  # the final models must be here (a committed record has none): a clear error otherwise
rs = study.risk_study
art = pipeline.policy_signals(study, P, il, calib, runs, S.signal_data)
ctx = S.signal_context()
estimators = {s.estimator: risk.build(s.estimator, s.params, ctx) for s in rs.signals}
[r.artifact.dir.name for r in runs]

# %%
def make(d):
    a = study.algo
    agent = (() if a.name == "ddpg" and not a.previous_action and a.encoder_dtype == "float32"
             else (a.name, a.previous_action, a.encoder_dtype))
    policies = [(r.artifact.name, str(r.artifact.path("final_model.zip")), study.algo.action_noise,
                 r.input_dirs.get("imitation") if study.algo.encoder == "il_features" else None, *agent) for r in runs]
    rows, images = riskstudy.rollouts(policies, list(study.env.all_maps), rs.policy_episodes_per_map, study.seed,
                                      study.env.image_size, study.env.env_kwargs(rs.duration), workers=1, first_index=2)
    rows = riskstudy.add_labels(rows, rs.horizons)
    rows["condition"] = rows["policy"].map({r.artifact.name: r.condition.name for r in runs})
    signals = riskstudy.compute_signals(estimators, images, rows[["gap", "ttc"]].to_dict("records"), study.seed)
    for name, v in signals.items():
        rows[f"signal_{name}"] = v
    score = riskstudy.scores(rows, signals)
    subsets = {"all runs": np.ones(len(rows), bool), **{c: (rows["condition"] == c).to_numpy() for c in dict.fromkeys(r.condition.name for r in runs)}}
    table = riskstudy.auroc_table(rows, score, rs.horizons, rs.n_boot, study.seed, {}, subsets).drop(columns="ms_per_state")
    with artifacts.atomic_path(d / "states.csv.gz") as tmp:
        rows.to_csv(tmp, index=False, float_format="%.6g", compression={"method": "gzip", "mtime": 0})
    table.to_csv(d / "risk_signal_policies.csv", index=False)


art.ensure(make)
rows = pd.read_csv(art.path("states.csv.gz"))
table = pd.read_csv(art.path("risk_signal_policies.csv"))
artifacts.write_table(table.set_index(["subset", "signal", "outcome", "k"]), P.figures, "risk_signal_policies", floatfmt=".3g")
rows.drop_duplicates(["policy", "map", "episode"]).groupby(["condition", "termination"]).size().unstack(fill_value=0)

# %%
k_mid = sorted(rs.horizons)[len(rs.horizons) // 2]
view = table[(table["subset"] == "all runs") & (table["k"] == k_mid)]
view.pivot_table(index="signal", columns="outcome", values=["auroc", "auroc_lo", "auroc_hi"]).round(3)
