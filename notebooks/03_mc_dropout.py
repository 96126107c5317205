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
# # 03 · MC-dropout uncertainty: Table I, Fig. 3, and the risk calibration
#
# Paper §III-A *Estimating variance* (Algorithm 1) and §IV-A: a single trained network and
# a single evaluation set (the held-out map), evaluated with three MC-dropout configs
# (p, N) = (0.2, 10), (0.3, 20), (0.4, 20). Metrics: MSE and L1 of the MC mean; the NLL
# twice, as printed in the paper (with its sign slip, only to compare numbers) and the
# standard Gaussian NLL. Last, the *calibration* of the placebo risk estimators: the
# mc_dropout g = tanh(sqrt(Var)) on validation states, whose mean the `constant` placebo
# uses and whose values the `shuffled` placebo draws from.

# %% tags=["parameters"]
profile = "smoke"
overrides = {}

# %%
import numpy as np
import pandas as pd
import torch

from uarl import artifacts, pipeline, stages
from uarl.scenario import data
from uarl.imitation import train as imitation
from uarl.analysis import plots
from uarl.risk import estimators as risk
from uarl.imitation import uncertainty
from uarl.scenario.sim import TownEnv
from uarl.scenario.sim import pixels_of_others as others_in_view

S = stages.Stages(profile, overrides)  # the validated study and its artifacts, by stage
study, P = S.study, S.P
dataset, il = S.dataset, S.il
demos = data.load(dataset)
il.manifest()  # a clear error if 02_imitation has not run with these parameters
with np.load(il.path(imitation.SPLITS)) as z:
    splits = {k: z[k] for k in z.files}
model, ckpt = imitation.load_member(il.dir, 0, device=imitation.device(study.il.device),
                                    image_size=demos.images.shape[2], in_channels=demos.images.shape[1])
t1 = study.table1
rng = np.random.default_rng(study.seed)
eval_idx = np.sort(rng.choice(splits["eval"], size=min(t1.max_eval_samples, len(splits["eval"])), replace=False))
val_idx = np.sort(rng.choice(splits["val"], size=min(t1.max_val_samples, len(splits["val"])), replace=False))
print(f"evaluation: {len(eval_idx)} samples of {study.env.heldout_map!r} (held out); validation: {len(val_idx)}; trained with p = {ckpt['architecture']['dropout']}")

# %% [markdown]
# ## Table I (and the variance findings), as an artifact

# %%
from uarl.analysis.paper import TABLE1 as PAPER  # the paper's Table I: (p, N) -> NLL, MSE, L1
mc = pipeline.mc_evaluation(study, P, dataset, il)


def make(d):
    rows = []
    for c in t1.configs:
        torch.manual_seed(study.seed)
        mean, var = uncertainty.mc_predict(model, demos.images[eval_idx], uncertainty.MCConfig(c.p, c.N))
        m = uncertainty.metrics(demos.steering[eval_idx], mean, var)
        paper = tuple(PAPER.get((c.p, c.N), {}).get(k, np.nan) for k in ("NLL", "MSE", "L1"))
        rows.append({"p_dropout": c.p, "N": c.N, "NLL_paper_formula": m["NLL_paper"], "NLL_gaussian": m["NLL_gaussian"],
                     "MSE": m["MSE"], "L1": m["L1"], "mean_variance": m["mean_variance"],
                     "paper_NLL": paper[0], "paper_MSE": paper[1], "paper_L1": paper[2]})
    pd.DataFrame(rows).to_csv(d / "table1.csv", index=False)
    f3 = uncertainty.MCConfig(t1.fig3.p, t1.fig3.N)
    torch.manual_seed(study.seed)
    val_mean, val_var = uncertainty.mc_predict(model, demos.images[val_idx], f3)
    torch.manual_seed(study.seed)
    ev_mean, ev_var = uncertainty.mc_predict(model, demos.images[eval_idx], f3)
    artifacts.save_npz(d / "fig3_predictions.npz", ev_mean=ev_mean, ev_var=ev_var)
    ev_others = others_in_view(demos.images[eval_idx]) > 0
    ev_err2, val_err2 = (demos.steering[eval_idx] - ev_mean) ** 2, (demos.steering[val_idx] - val_mean) ** 2
    artifacts.write_json(d / "variance_findings.json", {
        "config": f"p={f3.p}, N={f3.N}",
        "mean_var_validation": float(val_var.mean()), "mean_var_evaluation": float(ev_var.mean()),
        "eval_over_val_variance_ratio": float(ev_var.mean() / val_var.mean()),
        "corr_var_sq_error_validation": float(np.corrcoef(val_var, val_err2)[0, 1]),
        "corr_var_sq_error_evaluation": float(np.corrcoef(ev_var, ev_err2)[0, 1]),
        "mean_var_eval_other_vehicle_in_view": float(ev_var[ev_others].mean()) if ev_others.any() else float("nan"),
        "mean_var_eval_empty_road": float(ev_var[~ev_others].mean()) if (~ev_others).any() else float("nan"),
    })


mc.ensure(make)
table1 = pd.read_csv(mc.path("table1.csv")).set_index(["p_dropout", "N"])
artifacts.write_table(table1, P.figures, "table1_mc_dropout")
findings = artifacts.read_json(mc.path("variance_findings.json"))
table1

# %% [markdown]
# ## Is the variance a signal? Validation vs held-out map, variance vs error
# A variance that is higher on the held-out map than on validation data, higher with
# another car in view, and positively correlated with the squared error is what the risk
# term needs. (The direct test, against collisions, is notebook 04.)

# %%
print(f"Variance on the held-out map is {'higher' if findings['eval_over_val_variance_ratio'] > 1 else 'NOT higher'} than on validation "
      f"(x{findings['eval_over_val_variance_ratio']:.2f}); corr(var, squared error) = "
      f"{findings['corr_var_sq_error_evaluation']:+.2f} on evaluation, {findings['corr_var_sq_error_validation']:+.2f} on validation; "
      f"mean var with another vehicle in view {findings['mean_var_eval_other_vehicle_in_view']:.4g} "
      f"vs empty road {findings['mean_var_eval_empty_road']:.4g}.")
pd.Series(findings)

# %% [markdown]
# ## Fig. 3
# Examples chosen by rule: the straight, empty-road frame with the lowest variance, and the
# frame with another vehicle in view with the highest variance, among the evaluation
# samples; the trace is the held-out map's first expert episode.

# %%
ego_row = TownEnv.default_config()["camera_ego_row"]
with np.load(mc.path("fig3_predictions.npz")) as z:
    ev_mean, ev_var = z["ev_mean"], z["ev_var"]
imgs, true = demos.images[eval_idx], demos.steering[eval_idx]
n_others = others_in_view(imgs)
easy_pool = np.flatnonzero(data.is_straight(true, study.data.T_straight) & (n_others == 0))
easy = easy_pool[np.argmin(ev_var[easy_pool])] if len(easy_pool) else int(np.argmin(ev_var))
obst_pool = np.flatnonzero(n_others > 0)
obst = obst_pool[np.argmax(ev_var[obst_pool])] if len(obst_pool) else int(np.argmax(ev_var))
frames = [{"image": imgs[i], "true": float(true[i]), "mean": float(ev_mean[i]), "var": float(ev_var[i]), "title": title}
          for i, title in ((easy, "straight road"), (obst, "another vehicle ahead"))]
s = demos.samples
held = study.env.heldout_map
ep_rows = np.flatnonzero((s["map"] == held).to_numpy() & (s["episode"] == s.loc[s["map"] == held, "episode"].min()).to_numpy())
torch.manual_seed(study.seed)
tr_mean, tr_var = uncertainty.mc_predict(model, demos.images[ep_rows], uncertainty.MCConfig(t1.fig3.p, t1.fig3.N))
trace = {"true": demos.steering[ep_rows], "mean": tr_mean, "var": tr_var, "title": f"one expert episode on {held!r} (held out)"}
fig = plots.uncertainty_demo(frames, trace, ego_row, f"p = {t1.fig3.p}, N = {t1.fig3.N}")
plots.save(fig, P.figures, "fig3_uncertainty_demo", close=False)

# %% [markdown]
# ## Risk calibration (for the placebo estimators)
# The MC estimator's g (`calibration.estimator`: `mc_dropout_fast` by default, the default aware
# condition's forward; `mc_dropout` in every profile up to the second edition) on `calibration.max_states` validation states (drawn with the seed):
# the `constant` placebo's g is their mean, the `shuffled` placebo draws from them, and
# the `untrained` placebo (a randomly initialised network) is rescaled to the same mean.

# %%
calib = S.calib
cal_cfg = study.calibration


def make_calibration(d):
    idx = np.sort(np.random.default_rng([study.seed, 1]).choice(splits["val"], size=min(cal_cfg.max_states, len(splits["val"])), replace=False))
    torch.manual_seed(study.seed)
    info, bank = risk.calibrate(model, demos.images[idx], cal_cfg.p, cal_cfg.N, untrained_seed=study.seed + 10_000,
                                estimator=cal_cfg.estimator, dtype=cal_cfg.dtype)
    artifacts.write_json(d / risk.CALIBRATION, info)
    artifacts.save_npz(d / risk.BANK, g=bank)


calib.ensure(make_calibration)
pd.Series({k: v for k, v in artifacts.read_json(calib.path(risk.CALIBRATION)).items() if k != "architecture"})
