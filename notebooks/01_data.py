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
# # 01 · Expert demonstrations and balancing
#
# Paper §III-A, *Data collection*: an expert drives, (image, steering) pairs are recorded,
# and the steering histogram is balanced by keeping every "straight" sample
# (|steering| <= `T_straight`) only with probability `p_straight`.
#
# Here the simulator is highway-env (`uarl/Town-v0`): curved "towns" with IDM traffic and
# parked cars; the expert is IDM/MOBIL driving the ego through the same continuous action
# space the RL agent uses. Every map is collected: the training maps and the held-out map.
# All parameters come from `params/<profile>.yaml` (defaults in `uarl/config.py`); by hand,
# `overrides = {"data.episodes_per_map": 3}` changes one.

# %% tags=["parameters"]
profile = "smoke"
overrides = {}

# %%
from uarl import config, stages
from uarl.scenario import data
from uarl.analysis import plots
from uarl.scenario.expert import expert_statistics
from uarl.scenario.sim import TownEnv

S = stages.Stages(profile, overrides)  # the validated study and its artifacts, by stage
study, P = S.study, S.P
dataset = S.dataset
speed_limit = TownEnv.default_config()["speed_limit"]
print(f"profile {profile!r}: dataset {dataset.dir}, figures in {P.figures}")
config.describe(study, "seed", "env", "data")

# %% [markdown]
# ## Collect (or reuse) the demonstrations
# The dataset is an artifact keyed by its parameters and code: a valid one is reused,
# otherwise the expert drives every map in parallel processes and the dataset (with the
# balanced index) is written to a staging folder that takes its final name only once the
# manifest, with every file's hash, is written.

# %%
def make(d):
    demos = data.collect(data.CollectConfig.of(study))
    kept = data.balance(demos.steering, study.data.T_straight, study.data.p_straight, study.seed)
    data.save(demos, d, kept)


dataset.ensure(make)
demos, kept = data.load(dataset), data.load_balanced(dataset)
print(f"{len(demos):,} samples from {len(demos.episodes)} episodes, {len(kept):,} after balancing; commit {demos.manifest['git_commit']}")

# %% [markdown]
# ## The expert
# Foundation requirement: at most 5% of episodes end in a collision, none leaves the road,
# and the mean speed is at least half the limit.

# %%
from uarl import artifacts

expert_stats = expert_statistics(demos.episodes, speed_limit)
expert_stats.index.name = "map"
artifacts.write_table(expert_stats, P.figures, "expert_statistics")
overall = expert_stats.loc["all"]
print(
    f"expert over {int(overall.episodes)} episodes: collisions {overall.collision_rate:.1%}, "
    f"off-road {overall.off_road_rate:.1%}, mean speed {overall.mean_speed:.2f} m/s "
    f"({overall.mean_speed_over_limit:.0%} of the {speed_limit:g} m/s limit)"
)
expert_stats.round(3)

# %% [markdown]
# ## Balancing (T_straight, p_straight)

# %%
counts = data.count_table(demos, kept, study.data.T_straight)
counts["split"] = ["evaluation (held out)" if m == study.env.heldout_map else ("" if m == "all" else "train/validation") for m in counts.index]
counts.index.name = "map"
artifacts.write_table(counts, P.figures, "data_counts")
counts

# %%
fig = plots.steering_distribution(demos.steering, kept, study.data.T_straight, study.data.p_straight)
plots.save(fig, P.figures, "fig2_steering_distribution", close=False)

# %% [markdown]
# ## What the camera sees
# Ego-centric bird's-eye frames (the ego is the green car; traffic blue, parked cars
# orange), with the expert's steering (negative = left). Four frames per map, drawn at
# random with the study seed.

# %%
import numpy as np

rng = np.random.default_rng(study.seed)
picks = []
for m in study.env.all_maps:
    idx = np.flatnonzero(demos.samples["map"].to_numpy() == m)
    picks += sorted(rng.choice(idx, size=min(4, len(idx)), replace=False).tolist())
labels = [f"{demos.samples['map'][i]} steer {demos.steering[i]:+.2f}" for i in picks]
fig = plots.frame_grid(demos.images[picks], labels, cols=4)
plots.save(fig, P.figures, "camera_frames", close=False)
