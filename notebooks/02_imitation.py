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
# # 02 · Imitation learning: ResNet18 with dropout, Huber loss
#
# Paper §III-A, *Imitation learning*: a ResNet18 variant with a dropout layer after each
# convolutional block maps the camera image to steering, trained with the Huber loss.
# Splits are by episode: train/validation from the training maps, the held-out map is
# the evaluation set. Early stopping on validation loss. Defaults: smoke scale.

# %% tags=["parameters"]
profile = "smoke"
seed = 0
heldout_map = "large"
dropout = 0.3
width = 32
huber_delta = 1.0
lr = 1e-3
weight_decay = 1e-5
batch_size = 128
max_epochs = 2
patience = 4
val_fraction = 0.2
flip = True
reuse = True

# %%
import numpy as np
import torch

from uarl import artifacts, data, imitation, plots
from uarl.paths import paths

cfg = imitation.ILConfig(
    heldout_map=heldout_map, dropout=dropout, width=width, huber_delta=huber_delta, lr=lr, weight_decay=weight_decay,
    batch_size=batch_size, max_epochs=max_epochs, patience=patience, val_fraction=val_fraction, flip=flip, seed=seed,
)
P = paths(profile)
demos = data.load(P.data)  # fails with a clear message if 01_data has not run
kept = data.load_balanced(P.data)
splits = imitation.split_by_episode(demos.samples, kept, heldout_map, val_fraction, seed)
print({k: len(v) for k, v in splits.items()}, "samples; device", imitation.device(cfg.device), "; torch threads", torch.get_num_threads())

# %% [markdown]
# ## Train (or reuse a checkpoint trained with the same config on the same data)

# %%
from dataclasses import asdict

P.imitation.mkdir(parents=True, exist_ok=True)
identity = {"config": asdict(cfg), "dataset": demos.manifest["params"], "balanced": artifacts.read_json(P.data / data.BALANCED_MANIFEST)["params"]}
manifest_path = P.imitation / imitation.MANIFEST
if reuse and artifacts.same_params(manifest_path, identity) and (P.imitation / imitation.CHECKPOINT).exists():
    model, _ = imitation.load_checkpoint(P.imitation / imitation.CHECKPOINT, device=imitation.device(cfg.device))
    import pandas as pd

    history = pd.read_csv(P.imitation / imitation.HISTORY)
    print("reusing", P.imitation / imitation.CHECKPOINT)
else:
    model, history, best = imitation.train(cfg, demos.images, demos.steering, splits, P.imitation, demos.manifest)
    artifacts.save_npz(P.imitation / imitation.SPLITS, **splits)
    artifacts.write_json(manifest_path, artifacts.manifest("imitation", identity, seed, **best))
history

# %%
fig = plots.training_curves(history)
plots.save(fig, P.figures, "il_training_curves", close=False)

# %% [markdown]
# ## Validation and evaluation error (dropout off)
# Paper reference: validation MSE ≈ 0.06 (RMSE 0.245), evaluation MSE 0.1596 (RMSE 0.399).

# %%
import pandas as pd

results, sets = {}, {}
for name in ("val", "eval"):
    idx = splits[name]
    pred = imitation.predict(model, demos.images, idx)
    results[name] = imitation.regression_metrics(demos.steering[idx], pred)
    sets[{"val": "validation", "eval": f"evaluation ({heldout_map}, held out)"}[name]] = (demos.steering[idx], pred)
paper = {"val": {"MSE": 0.06, "RMSE": 0.245}, "eval": {"MSE": 0.1596, "RMSE": 0.399}}
table = pd.DataFrame({f"{k} ({s})": {"ours": results[s][k], "paper": paper[s][k]} for s in ("val", "eval") for k in ("MSE", "RMSE")}).T
artifacts.write_json(P.imitation / imitation.METRICS, {"validation": results["val"], "evaluation": results["eval"], "paper": paper})
print(f"validation RMSE {results['val']['RMSE']:.3f} (paper 0.245); evaluation RMSE {results['eval']['RMSE']:.3f} (paper 0.399)")
table.round(4)

# %%
fig = plots.predicted_vs_true(sets)
plots.save(fig, P.figures, "il_predicted_vs_true", close=False)
