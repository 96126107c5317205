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
# # 04 · Risk-signal validity: does the uncertainty predict a collision?
#
# Before any RL: the risk term can only steer the agent away from danger if its signal
# is higher where danger is. Here two policies that get into trouble (uniformly random
# actions; the expert with perturbation windows: a held steering drift, or braking
# disabled) drive the training maps and the held-out map, and every state is logged with
# every estimator's signal and the simulator's ground truth (speed, gap and time to
# collision to the nearest object ahead in the ego's path, lateral offset). Each signal
# alone is scored by how well it ranks the states followed by a collision (or by leaving
# the road) within k steps: AUROC and AUPRC with episode-cluster bootstrap 95% CIs, and the
# AUROC gain from adding an uncertainty signal to a logistic model on speed, gap and
# lateral offset (out of fold by episode). Costs are measured in the same run.

# %% tags=["parameters"]
profile = "smoke"
overrides = {}

# %%
import numpy as np
import pandas as pd
import torch
from IPython.display import display

from uarl import artifacts, config, pipeline, stages
from uarl.analysis import plots
from uarl.risk import estimators as risk
from uarl.procedures import risk_study as riskstudy

S = stages.Stages(profile, overrides)  # the validated study and its artifacts, by stage
study, P = S.study, S.P
dataset, il, calib = S.dataset, S.il, S.calib
rs = study.risk_study
art = pipeline.risk_study(study, P, dataset, il, calib)
ctx = S.signal_context()
estimators = {s.estimator: risk.build(s.estimator, s.params, ctx) for s in rs.signals}  # fails now if an input is missing
config.describe(study, "risk_study")

# %% [markdown]
# ## Roll out, score, measure (an artifact: reused when parameters, inputs and code match)

# %%
def make(d):
    maps = list(study.env.all_maps)
    rows, images = riskstudy.rollouts(rs.policies, maps, rs.episodes_per_map, study.seed, study.env.image_size,
                                      study.env.env_kwargs(rs.duration), workers=study.data.workers)
    rows = riskstudy.add_labels(rows, rs.horizons)
    infos = rows[["gap", "ttc"]].to_dict("records")
    signals = riskstudy.compute_signals(estimators, images, infos, study.seed)
    for name, v in signals.items():
        rows[f"signal_{name}"] = v
    torch.manual_seed(study.seed)
    cost = riskstudy.cost_ms_per_state(estimators, images, infos, rs.cost_calls)
    score = riskstudy.scores(rows, signals)
    held = (rows["map"] == study.env.heldout_map).to_numpy()
    subsets = {"all": np.ones(len(rows), bool), "train_maps": ~held, "heldout_map": held}
    table = riskstudy.auroc_table(rows, score, rs.horizons, rs.n_boot, study.seed, cost, subsets)
    gain = riskstudy.logistic_gain(rows, signals, rs.horizons, rs.cv_folds, rs.n_boot, study.seed)
    if rs.signal_draws > 1:  # the stochastic signals drawn again on the same states (risk_study.signal_draws)
        draws = riskstudy.compute_signal_draws(estimators, images, infos, study.seed, rs.signal_draws, first=signals)
        riskstudy.save_draws(d / "signal_draws.csv.gz", draws)
        riskstudy.draw_table(rows, draws, rs.horizons, rs.cv_folds).to_csv(d / "risk_signal_draws.csv", index=False)
        riskstudy.draw_difference(rows, draws, rs.horizons, rs.n_boot, study.seed).to_csv(
            d / "risk_signal_draws_difference.csv", index=False)
    with artifacts.atomic_path(d / "states.csv.gz") as tmp:
        rows.to_csv(tmp, index=False, float_format="%.6g", compression={"method": "gzip", "mtime": 0})
    table.to_csv(d / "risk_signal.csv", index=False)
    gain.to_csv(d / "risk_signal_gain.csv", index=False)


art.ensure(make)
rows = pd.read_csv(art.path("states.csv.gz"))
table = pd.read_csv(art.path("risk_signal.csv"))
gain = pd.read_csv(art.path("risk_signal_gain.csv"))
ends = rows.drop_duplicates("episode_id").groupby(["policy", "map", "termination"]).size().unstack(fill_value=0)
ends

# %% [markdown]
# ## AUROC of each signal alone
# One row per signal x outcome x k (all maps pooled); `figures/risk_signal.csv` also has
# the training maps and the held-out map apart (column `subset`).

# %%
main = table[table["subset"] == "all"][["signal", "outcome", "k", "auroc", "auroc_lo", "auroc_hi", "auprc", "ms_per_state",
                                         "base_rate", "positives", "states", "episodes"]].reset_index(drop=True)
artifacts.write_table(main.set_index(["signal", "outcome", "k"]), P.figures, "risk_signal", floatfmt=".3g")
artifacts.write_table(table.set_index(["subset", "signal", "outcome", "k"]), P.figures, "risk_signal_by_subset", floatfmt=".3g")
main.pivot_table(index="signal", columns=["outcome", "k"], values="auroc").round(3)

# %% [markdown]
# ## What an uncertainty signal adds to speed, gap and lateral offset

# %%
artifacts.write_table(gain.set_index(["signal", "outcome", "k"]), P.figures, "risk_signal_gain", floatfmt=".3g")
gain.round(3)

# %% [markdown]
# ## Which signals order the states alike (Spearman's rank correlation, all maps pooled)
# A single-pass signal (`mahalanobis`: one deterministic pass and a quadratic form) can stand in for
# MC dropout only where it ranks the states alike *and* carries the outcome (the AUROC table above).

# %%
signals = {c[len("signal_"):]: rows[c].to_numpy() for c in rows.columns if c.startswith("signal_")}
ranks = riskstudy.rank_correlations(rows, signals)
artifacts.write_table(ranks, P.figures, "risk_signal_rank_correlation", floatfmt=".3f")
ranks.round(3)

# %% [markdown]
# ## Draw to draw: how much of an MC signal's AUROC is its masks
# Every stochastic signal (MC dropout's masks) drawn `risk_study.signal_draws` times on the same states (torch
# seeded per draw, `riskstudy.draw_seed`): its AUROC's spread between draws, and how alike two draws order the
# states, and its AUROC gain over speed + gap + lateral offset per draw. Then each one's draw-averaged AUROC minus the first one's (the paper's `mc_dropout`), with a 95%
# interval over episodes *and* draws: two implementations of one estimator are told apart only outside it.

# %%
if rs.signal_draws > 1:
    draw_tab = pd.read_csv(art.path("risk_signal_draws.csv"))
    draw_diff = pd.read_csv(art.path("risk_signal_draws_difference.csv"))
    artifacts.write_table(draw_tab.set_index(["signal", "outcome", "k"]), P.figures, "risk_signal_draws", floatfmt=".3g")
    artifacts.write_table(draw_diff.set_index(["signal", "vs", "outcome", "k"]), P.figures, "risk_signal_draws_difference",
                          floatfmt=".3g")
    display(draw_tab.round(3), draw_diff.round(3))
else:
    print("risk_study.signal_draws = 1: one draw per signal (no draw-to-draw tables)")

# %% [markdown]
# ## ROC curves (all maps; collision and leaving the road within the middle horizon)

# %%
k_mid = sorted(rs.horizons)[len(rs.horizons) // 2]
score = riskstudy.scores(rows, signals)
curves = {o: riskstudy.roc_curves(rows, score, o, k_mid) for o in ("collision", "off_road")}
fig = plots.risk_signal_roc(curves, main, k_mid)
plots.save(fig, P.figures, "fig_risk_signal_roc", close=False)

# %%
col = main[(main["outcome"] == "collision") & (main["k"] == k_mid)].set_index("signal")
for name in signals:
    r = col.loc[name]
    print(f"{name:16s} collision within {k_mid}: AUROC {r.auroc:.3f} [{r.auroc_lo:.3f}, {r.auroc_hi:.3f}], "
          f"AUPRC {r.auprc:.3f} (base rate {r.base_rate:.3f}), {r.ms_per_state:.2f} ms/state")
