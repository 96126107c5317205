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
# # 03 · MC-dropout uncertainty: Table I and Fig. 3
#
# Paper §III-A *Estimating variance* (Algorithm 1) and §IV-A: a single trained network and
# a single evaluation set (the held-out map), evaluated with three MC-dropout configs
# (p, N) = (0.2, 10), (0.3, 20), (0.4, 20). Metrics: MSE and L1 of the MC mean; the NLL
# twice, as printed in the paper (with its sign slip, only to compare numbers) and the
# standard Gaussian NLL. Defaults: smoke scale.

# %% tags=["parameters"]
profile = "smoke"
seed = 0
heldout_map = "large"
configs = [[0.2, 10], [0.3, 20], [0.4, 20]]
fig3_config = [0.3, 20]
max_eval_samples = 2000
max_val_samples = 1000

# %%
import numpy as np
import pandas as pd

from uarl import artifacts, data, imitation, plots, uncertainty
from uarl.paths import paths
from uarl.sim import PARKED_COLOR, TRAFFIC_COLOR, TownEnv

mc_configs = [uncertainty.MCConfig(p, int(n)) for p, n in configs]  # validated before any work
fig3_cfg = uncertainty.MCConfig(fig3_config[0], int(fig3_config[1]))
P = paths(profile)
demos = data.load(P.data)
splits_path = P.imitation / imitation.SPLITS
if not splits_path.exists():
    raise FileNotFoundError(f"no {splits_path}: run notebooks/02_imitation first")
with np.load(splits_path) as z:
    splits = {k: z[k] for k in z.files}
if len(splits["eval"]) == 0:
    raise ValueError(f"the dataset has no samples of the held-out map {heldout_map!r}: no evaluation set")
model, ckpt = imitation.load_checkpoint(
    P.imitation / imitation.CHECKPOINT, device=imitation.device(), image_size=demos.images.shape[2], in_channels=demos.images.shape[1]
)
rng = np.random.default_rng(seed)
eval_idx = np.sort(rng.choice(splits["eval"], size=min(max_eval_samples, len(splits["eval"])), replace=False))
val_idx = np.sort(rng.choice(splits["val"], size=min(max_val_samples, len(splits["val"])), replace=False))
print(f"evaluation: {len(eval_idx)} samples of {heldout_map!r}; validation: {len(val_idx)}; trained with p = {ckpt['architecture']['dropout']}")

# %% [markdown]
# ## Table I

# %%
import torch

PAPER = {(0.2, 10): (7085.3, 0.160, 0.307), (0.3, 20): (516.83, 0.235, 0.373), (0.4, 20): (190.6, 0.327, 0.440)}
rows, preds = [], {}
for cfg in mc_configs:
    torch.manual_seed(seed)
    mean, var = uncertainty.mc_predict(model, demos.images[eval_idx], cfg)
    preds[(cfg.p, cfg.N)] = (mean, var)
    m = uncertainty.metrics(demos.steering[eval_idx], mean, var)
    paper = PAPER.get((cfg.p, cfg.N), (np.nan,) * 3)
    rows.append({"p_dropout": cfg.p, "N": cfg.N, "NLL_paper_formula": m["NLL_paper"], "NLL_gaussian": m["NLL_gaussian"],
                 "MSE": m["MSE"], "L1": m["L1"], "mean_variance": m["mean_variance"],
                 "paper_NLL": paper[0], "paper_MSE": paper[1], "paper_L1": paper[2]})
table1 = pd.DataFrame(rows).set_index(["p_dropout", "N"])
artifacts.write_table(table1, P.figures, "table1_mc_dropout")
table1

# %% [markdown]
# ## Is the variance a signal? Validation vs held-out map, variance vs error

# %%
torch.manual_seed(seed)
val_mean, val_var = uncertainty.mc_predict(model, demos.images[val_idx], fig3_cfg)
ev_mean, ev_var = preds.get((fig3_cfg.p, fig3_cfg.N)) or uncertainty.mc_predict(model, demos.images[eval_idx], fig3_cfg)


def others_in_view(images: np.ndarray) -> np.ndarray:
    """Pixels of traffic or parked cars in each camera frame."""
    px = images.transpose(0, 2, 3, 1)
    return (np.all(px == TRAFFIC_COLOR, axis=-1) | np.all(px == PARKED_COLOR, axis=-1)).sum(axis=(1, 2))


ev_others = others_in_view(demos.images[eval_idx]) > 0
ev_err2 = (demos.steering[eval_idx] - ev_mean) ** 2
val_err2 = (demos.steering[val_idx] - val_mean) ** 2
findings = {
    "config": f"p={fig3_cfg.p}, N={fig3_cfg.N}",
    "mean_var_validation": float(val_var.mean()),
    "mean_var_evaluation": float(ev_var.mean()),
    "eval_over_val_variance_ratio": float(ev_var.mean() / val_var.mean()),
    "corr_var_sq_error_validation": float(np.corrcoef(val_var, val_err2)[0, 1]),
    "corr_var_sq_error_evaluation": float(np.corrcoef(ev_var, ev_err2)[0, 1]),
    "mean_var_eval_other_vehicle_in_view": float(ev_var[ev_others].mean()) if ev_others.any() else float("nan"),
    "mean_var_eval_empty_road": float(ev_var[~ev_others].mean()) if (~ev_others).any() else float("nan"),
}
artifacts.write_json(P.imitation / "variance_findings.json", findings)
pd.Series(findings)

# %% [markdown]
# The numbers above decide whether the RL stage has a signal: a variance that is higher on
# the held-out map than on validation data, higher with another car in view, and
# positively correlated with the squared error is what the risk term needs.

# %%
verdict = []
verdict.append("higher" if findings["eval_over_val_variance_ratio"] > 1 else "NOT higher")
print(f"Variance on the held-out map is {verdict[0]} than on validation "
      f"(x{findings['eval_over_val_variance_ratio']:.2f}); corr(var, squared error) = "
      f"{findings['corr_var_sq_error_evaluation']:+.2f} on evaluation, {findings['corr_var_sq_error_validation']:+.2f} on validation; "
      f"mean var with another vehicle in view {findings['mean_var_eval_other_vehicle_in_view']:.4g} "
      f"vs empty road {findings['mean_var_eval_empty_road']:.4g}.")

# %% [markdown]
# ## Fig. 3

# %%
from uarl.sim import TownEnv as _T

ego_row = _T.default_config()["camera_ego_row"]
imgs = demos.images[eval_idx]
true = demos.steering[eval_idx]
n_others = others_in_view(imgs)
easy_pool = np.flatnonzero((np.abs(true) <= 0.05) & (n_others == 0))
easy = easy_pool[np.argmin(ev_var[easy_pool])] if len(easy_pool) else int(np.argmin(ev_var))
obst_pool = np.flatnonzero(n_others > 0)
obst = obst_pool[np.argmax(ev_var[obst_pool])] if len(obst_pool) else int(np.argmax(ev_var))
frames = [
    {"image": imgs[i], "true": float(true[i]), "mean": float(ev_mean[i]), "var": float(ev_var[i]), "title": title}
    for i, title in ((easy, "straight road"), (obst, "another vehicle ahead"))
]
# one whole expert episode of the held-out map
s = demos.samples
ep_rows = np.flatnonzero((s["map"] == heldout_map).to_numpy() & (s["episode"] == s.loc[s["map"] == heldout_map, "episode"].min()).to_numpy())
torch.manual_seed(seed)
tr_mean, tr_var = uncertainty.mc_predict(model, demos.images[ep_rows], fig3_cfg)
trace = {"true": demos.steering[ep_rows], "mean": tr_mean, "var": tr_var, "title": f"one expert episode on {heldout_map!r} (held out)"}
fig = plots.uncertainty_demo(frames, trace, ego_row, f"p = {fig3_cfg.p}, N = {fig3_cfg.N}")
plots.save(fig, P.figures, "fig3_uncertainty_demo", close=False)
