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
# # 02 · Imitation learning: ResNet18 with dropout, Huber loss (and an ensemble)
#
# Paper §III-A, *Imitation learning*: a ResNet18 variant with a dropout layer after each
# convolutional block maps the camera image to steering, trained with the Huber loss.
# Splits are by episode: train/validation from the training maps, the held-out map is the
# evaluation set. Early stopping on validation loss. `il.ensemble_size` networks are
# trained with seeds seed, seed+1, ... on the same split: member 0 is *the* IL network,
# the others serve the `ensemble` risk estimator.

# %% tags=["parameters"]
profile = "smoke"
overrides = {}

# %%
import pandas as pd
import torch

from uarl import artifacts, config, stages
from uarl.scenario import data
from uarl.imitation import train as imitation
from uarl.analysis import plots

S = stages.Stages(profile, overrides)  # the validated study and its artifacts, by stage
study, P = S.study, S.P
dataset = S.dataset
demos, kept = data.load(dataset), data.load_balanced(dataset)  # clear errors if 01_data has not run
splits = imitation.split_by_episode(demos.samples, kept, study.env.heldout_map, study.il.val_fraction, study.seed)
il = S.il
print({k: len(v) for k, v in splits.items()}, "samples; device", imitation.device(study.il.device), "; torch threads", torch.get_num_threads())
config.describe(study, "il")

# %% [markdown]
# ## Train (or reuse the artifact with the same parameters, data and code)

# %%
def make(d):
    artifacts.save_npz(d / imitation.SPLITS, **splits)
    metrics = imitation.train_ensemble(study.il, study.seed, dataset.path(data.DEMOS), splits, d)
    artifacts.write_json(d / imitation.METRICS, metrics)


il.ensure(make)
model, _ = imitation.load_member(il.dir, 0, device=imitation.device(study.il.device))
history = pd.read_csv(il.path(imitation.member_history(0)))
metrics = artifacts.read_json(il.path(imitation.METRICS))
pd.DataFrame({m: {"best_epoch": v["best_epoch"], "val_RMSE": v["val"]["RMSE"], "eval_RMSE": v["eval"]["RMSE"]} for m, v in metrics.items()}).T

# %%
fig = plots.training_curves(history)
plots.save(fig, P.figures, "il_training_curves", close=False)

# %% [markdown]
# ## Validation and evaluation error of the IL network (member 0, dropout off)
# Paper reference: validation MSE ≈ 0.06 (RMSE 0.245), evaluation MSE 0.1596 (RMSE 0.399).

# %%
m0 = metrics["member_0"]
from uarl.analysis.paper import IL as paper  # validation MSE ~0.06, evaluation 0.1596
table = pd.DataFrame({f"{k} ({s})": {"ours": m0[s][k], "paper": paper[s][k]} for s in ("val", "eval") for k in ("MSE", "RMSE")}).T
table.index.name = "metric"
artifacts.write_table(table, P.figures, "il_metrics")
print(f"validation RMSE {m0['val']['RMSE']:.3f} (paper 0.245); evaluation RMSE {m0['eval']['RMSE']:.3f} (paper 0.399)")
table.round(4)

# %%
sets = {name: (demos.steering[splits[s]], imitation.predict(model, demos.images, splits[s]))
        for s, name in (("val", "validation"), ("eval", f"evaluation ({study.env.heldout_map}, held out)"))}
fig = plots.predicted_vs_true(sets)
plots.save(fig, P.figures, "il_predicted_vs_true", close=False)
