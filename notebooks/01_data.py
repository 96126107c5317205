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
# # 01 · Expert demonstrations and balancing
#
# Paper §III-A, *Data collection*: an expert drives, (image, steering) pairs are recorded,
# and the steering histogram is balanced by keeping every "straight" sample
# (|steering| <= `T_straight`) only with probability `p_straight`.
#
# Here the simulator is highway-env (`uarl/Town-v0`): three curved "towns" with IDM
# traffic and parked cars; the expert is IDM/MOBIL driving the ego through the same
# continuous action space the RL agent uses. Run by hand, the defaults below are the
# smoke profile (a few hundred samples in well under a minute); `make paper` injects the
# paper profile (`params/paper.yaml`).

# %% tags=["parameters"]
profile = "smoke"
seed = 0
maps = ["track", "large", "oval"]
heldout_map = "large"
episodes_per_map = 2
image_size = 64
duration = 20.0
max_distance = 300.0
other_vehicles = 4
obstacles = 3
workers = 0
T_straight = 0.05
p_straight = 0.4
reuse = True

# %%
import pandas as pd

from uarl import data, plots
from uarl.expert import expert_statistics
from uarl.paths import paths
from uarl.sim import make_env

# Validate every parameter before any long work starts.
collect_cfg = data.CollectConfig(
    maps=maps, episodes_per_map=episodes_per_map, image_size=image_size, seed=seed, duration=duration,
    max_distance=max_distance, other_vehicles=other_vehicles, obstacles=obstacles, workers=workers,
)
balance_cfg = data.BalanceConfig(T_straight=T_straight, p_straight=p_straight, seed=seed)
data.check_heldout(maps, heldout_map)
P = paths(profile)
P.figures.mkdir(parents=True, exist_ok=True)
speed_limit = make_env(maps[0]).unwrapped.config["speed_limit"]
print(f"profile {profile!r}: data in {P.data}, figures in {P.figures}")

# %% [markdown]
# ## Collect (or reuse) the demonstrations
# A dataset whose manifest records exactly these parameters is reused; otherwise the
# expert drives `episodes_per_map` episodes on every map, in parallel processes.

# %%
demos = data.collect_or_load(collect_cfg, P.data, reuse=reuse)
print(f"{len(demos):,} samples from {len(demos.episodes)} episodes; manifest commit {demos.manifest['git_commit']}")

# %% [markdown]
# ## The expert
# Foundation requirement: at most 5% of episodes end in a collision, none leaves the road,
# and the mean speed is at least half the limit.

# %%
expert_stats = expert_statistics(demos.episodes, speed_limit)
expert_stats.to_csv(P.data / "expert_statistics.csv")
expert_stats.round(3)

# %%
overall = expert_stats.loc["all"]
print(
    f"expert over {int(overall.episodes)} episodes: collisions {overall.collision_rate:.1%}, "
    f"off-road {overall.off_road_rate:.1%}, mean speed {overall.mean_speed:.2f} m/s "
    f"({overall.mean_speed_over_limit:.0%} of the {speed_limit:g} m/s limit)"
)
demos.episodes.groupby(["map", "termination"]).size().unstack(fill_value=0)

# %% [markdown]
# ## Balancing (T_straight, p_straight)

# %%
kept = data.balance(demos.steering, balance_cfg)
data.save_balanced(kept, P.data, balance_cfg, demos.manifest)
counts = data.count_table(demos, kept, T_straight)
counts["split"] = ["evaluation (held out)" if m == heldout_map else ("" if m == "all" else "train/validation") for m in counts.index]
counts.to_csv(P.data / "counts.csv")
counts

# %%
fig = plots.steering_distribution(demos.steering, kept, T_straight, p_straight)
plots.save(fig, P.figures, "fig2_steering_distribution", close=False)

# %% [markdown]
# ## What the camera sees
# Ego-centric bird's-eye frames (the ego is the green car; traffic blue, parked cars
# orange), with the expert's steering (negative = left).

# %%
import numpy as np

rng = np.random.default_rng(seed)
picks = []
for m in maps:
    idx = np.flatnonzero(demos.samples["map"].to_numpy() == m)
    picks += sorted(rng.choice(idx, size=min(4, len(idx)), replace=False).tolist())
labels = [f"{demos.samples['map'][i]} steer {demos.steering[i]:+.2f}" for i in picks]
fig = plots.frame_grid(demos.images[picks], labels, cols=4)
plots.save(fig, P.figures, "camera_frames", close=False)
