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
# # 05 · Results: collision speed, headline table, variance figures
#
# Paper §IV-B. Reads the logs of 04 only (no training): Fig. 4 (collision speed of both
# conditions), the headline table (the paper: 2.092 -> 1.932 m/s, -7.64%) with a
# bootstrap 95% interval that resamples whole seeds, Figs. 5 and 6 (variance along an
# episode and in single states), and learning curves.

# %% tags=["parameters"]
profile = "smoke"
seed = 0
n_boot = 10000

# %%
import numpy as np
import pandas as pd

from uarl import artifacts, plots, rl, stats
from uarl.paths import paths
from uarl.sim import PARKED_COLOR, TRAFFIC_COLOR

P = paths(profile)
P.figures.mkdir(parents=True, exist_ok=True)
episodes, collisions = rl.load_logs(P.rl)
print(f"{len(episodes):,} episodes and {len(collisions):,} collisions from {episodes.groupby(['condition', 'seed']).ngroups} runs")

# %% [markdown]
# ## Fig. 4: collision speed

# %%
fig = plots.collision_speed_histograms(collisions)
plots.save(fig, P.figures, "fig4_collision_speed", close=False)

# %% [markdown]
# ## Headline table

# %%
table = stats.headline_table(episodes, collisions)
ci = stats.seed_bootstrap_relative_change(collisions, n_boot=n_boot, seed=seed)
table["relative_change_vs_baseline"] = np.nan
table["ci95_low"] = np.nan
table["ci95_high"] = np.nan
if "uncertainty_aware" in table.index:
    table.loc["uncertainty_aware", ["relative_change_vs_baseline", "ci95_low", "ci95_high"]] = [ci["relative_change"], ci["ci_low"], ci["ci_high"]]
paper = pd.DataFrame({"mean_collision_speed": {"baseline": 2.092, "uncertainty_aware": 1.932},
                      "relative_change_vs_baseline": {"baseline": np.nan, "uncertainty_aware": -0.0764}}).add_prefix("paper_")
table = table.join(paper)
table.index.name = "condition"
artifacts.write_table(table, P.figures, "headline")
table

# %%
excludes = np.isfinite(ci["ci_low"]) and (ci["ci_low"] > 0 or ci["ci_high"] < 0)
print(f"mean collision speed change (uncertainty-aware vs baseline): {ci['relative_change']:+.2%}, "
      f"95% seed-bootstrap CI [{ci['ci_low']:+.2%}, {ci['ci_high']:+.2%}] -> "
      + ("the interval EXCLUDES zero." if excludes else "the interval does NOT exclude zero: no evidence of a difference at this scale."))

# %% [markdown]
# ## Learning curves

# %%
fig = plots.learning_curves(episodes)
plots.save(fig, P.figures, "learning_curves", close=False)

# %% [markdown]
# ## Fig. 5 and Fig. 6: the variance in the uncertainty-aware runs

# %%
recs = []
for d in sorted(P.rl.glob("uncertainty_aware_seed*")):
    recs += rl.load_recordings(d)
if not recs:
    raise FileNotFoundError(f"no recorded uncertainty-aware episodes under {P.rl}: run notebooks/04_ddpg with that condition")
obstacle = [r for r in recs if r["termination"] == "collision" and r["hit"] == "obstacle"]
crashes = [r for r in recs if r["termination"] == "collision"]
pool = obstacle or crashes or recs
rec = max(pool, key=lambda r: len(r["variance"]))
n = len(rec["variance"])
marks = sorted(set(np.linspace(max(0, n - 40), n - 1, 4).astype(int).tolist()))
fig = plots.variance_episode(rec, marks)
plots.save(fig, P.figures, "fig5_variance_episode", close=False)


# %%
def others_in_view(img):
    px = img.transpose(1, 2, 0)
    return int((np.all(px == TRAFFIC_COLOR, -1) | np.all(px == PARKED_COLOR, -1)).sum())


frames = [(r, i) for r in recs for i in range(len(r["variance"]))]
calm = [(r, i) for r, i in frames if others_in_view(r["images"][i]) == 0 and abs(r["lateral_offset"][i]) < 1.0]
low_r, low_i = min(calm or frames, key=lambda x: x[0]["variance"][x[1]])
states = [{"image": low_r["images"][low_i], "variance": float(low_r["variance"][low_i]), "label": "normal driving (low risk)"}]
risky = sorted(crashes or recs, key=lambda r: -r["variance"][-1])[:3]
for r in risky:
    states.append({"image": r["images"][-1], "variance": float(r["variance"][-1]),
                   "label": f"at {r['termination']}" + (f" ({r['hit']})" if r["hit"] else "")})
fig = plots.variance_states(states)
plots.save(fig, P.figures, "fig6_variance_states", close=False)
pd.DataFrame([{k: v for k, v in s.items() if k != "image"} for s in states])

# %% [markdown]
# ## Manifest of the figures
# What produced this folder: the profile's parameters (every notebook's section), the
# runs, and the code version.

# %%
import yaml

from uarl.paths import ROOT

profile_params = yaml.safe_load((ROOT / "params" / f"{profile}.yaml").read_text())
runs = episodes.groupby(["condition", "seed"]).agg(episodes=("episode", "size"), last_step=("end_step", "max")).reset_index()
artifacts.write_json(P.figures / "manifest.json", artifacts.manifest(
    "figures", profile_params, seed, profile=profile,
    scale=("full scale of this study's paper profile (3 seeds x 12,000 DDPG steps per condition); the paper does not "
           "state its RL budget" if profile == "paper" else f"{profile} profile (tiny scale, not for conclusions)"),
    runs=runs.to_dict("records")))
