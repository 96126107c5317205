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
# # 04 · DDPG: baseline vs uncertainty-aware
#
# Paper §III-B (MDP, reward with speed-dependent penalty, DDPG, Algorithm 2). Two
# conditions, identical in everything but the risk coefficient:
#
# * **baseline**: `R = l_task R_task - l_coll v^2 1[collision]`;
# * **uncertainty-aware**: the same `- l_risk v^2 tanh(sqrt(Var))`, Var the MC-dropout
#   variance of the IL network (02) on the current camera image.
#
# Every (condition, seed) run is an independent process with its own progress bar;
# runs resume from their last checkpoint if interrupted. Defaults: smoke scale.

# %% tags=["parameters"]
profile = "smoke"
seed = 0
seeds = [0]
conditions = ["baseline", "uncertainty_aware"]
total_steps = 300
maps = ["track", "oval"]
n_envs = 2
image_size = 64
duration = 40.0
max_distance = 300.0
other_vehicles = 4
obstacles = 3
waypoint_tolerance = 2.5
l_task = 1.0
l_coll = 0.1
l_risk = 0.02
mc_p = 0.3
mc_N = 20
gamma = 0.98
tau = 0.005
learning_rate = 1e-4
buffer_size = 5000
learning_starts = 100
batch_size = 128
action_noise = 0.15
net_arch = [64, 64]
cnn_features = 64
share_features_extractor = False
gradient_steps = 1
checkpoint_every = 1000
record_every = 25
max_recorded = 40
workers = 0
random_episodes_per_map = 5

# %%
import numpy as np
import pandas as pd

from uarl import artifacts, imitation, rl
from uarl.paths import paths

P = paths(profile)
base = rl.RLConfig(
    total_steps=total_steps, maps=maps, n_envs=n_envs, image_size=image_size, duration=duration, max_distance=max_distance,
    other_vehicles=other_vehicles, obstacles=obstacles, waypoint_tolerance=waypoint_tolerance, l_task=l_task, l_coll=l_coll, l_risk=l_risk, mc_p=mc_p, mc_N=mc_N,
    il_checkpoint=str(P.imitation / imitation.CHECKPOINT), gamma=gamma, tau=tau, learning_rate=learning_rate,
    buffer_size=buffer_size, learning_starts=learning_starts, batch_size=batch_size, gradient_steps=gradient_steps, action_noise=action_noise,
    net_arch=net_arch, cnn_features=cnn_features, share_features_extractor=share_features_extractor, checkpoint_every=checkpoint_every, record_every=record_every,
    max_recorded=max_recorded,
)
runs = rl.study(base, seeds, conditions)  # validated: condition names, coefficients, (p, N), maps
for r in runs:
    rl.check_il_checkpoint(r)  # missing or mismatched IL network: fail now, before any training
pd.DataFrame([{"run": r.name, "l_risk used": r.coefficients().l_risk, "steps": r.total_steps} for r in runs])

# %% [markdown]
# ## How big is the risk term?
# The paper gives no coefficients. With the IL network's mean variance on validation data
# (from 03), the risk cost at a cruising speed compared with the task reward there:

# %%
findings_path = P.imitation / "variance_findings.json"
if findings_path.exists():
    f = artifacts.read_json(findings_path)
    v, spacing, dt = 8.0, 5.0, 0.2  # m/s, waypoint spacing (m), policy period (s)
    task_per_step = l_task * v * dt / spacing
    risk_per_step = l_risk * v**2 * np.tanh(np.sqrt(f["mean_var_validation"]))
    print(f"at {v} m/s: task reward {task_per_step:.3f}/step, risk cost {risk_per_step:.3f}/step "
          f"({risk_per_step / task_per_step:.0%} of it) at the validation mean Var {f['mean_var_validation']:.4g}; "
          f"a collision at 5 m/s costs {l_coll * 25:.2f}")

# %% [markdown]
# ## A random policy on the same maps (the yardstick for "learned to drive")

# %%
random_ref = rl.random_policy_distance(maps, random_episodes_per_map, seed, image_size, duration=duration, max_distance=max_distance,
                                       other_vehicles=other_vehicles, obstacles=obstacles, waypoint_tolerance=waypoint_tolerance)
P.rl.mkdir(parents=True, exist_ok=True)
with artifacts.atomic_path(P.rl / "random_policy.csv") as tmp:
    random_ref.to_csv(tmp, index=False)
print(f"random policy: {random_ref['distance'].mean():.1f} m per episode over {len(random_ref)} episodes")

# %% [markdown]
# ## Train every run (parallel processes, one bar each)

# %%
rl.run_all(runs, P.rl, workers=workers)

# %% [markdown]
# ## Did the baseline learn to drive?
# In the last tenth of training, mean distance per episode against 3x the random policy's.

# %%
episodes, collisions = rl.load_logs(P.rl)
rows = []
for (cond, s), ep in episodes.groupby(["condition", "seed"]):
    last = ep[ep["end_step"] > 0.9 * total_steps]
    rows.append({"condition": cond, "seed": s, "episodes": len(ep), "last_tenth_episodes": len(last),
                 "last_tenth_mean_distance": last["distance"].mean(), "random_mean_distance": random_ref["distance"].mean()})
learned = pd.DataFrame(rows)
learned["ratio_to_random"] = learned["last_tenth_mean_distance"] / learned["random_mean_distance"]
learned["learned_to_drive"] = learned["ratio_to_random"] >= 3
with artifacts.atomic_path(P.rl / "learned_check.csv") as tmp:
    learned.to_csv(tmp, index=False)
learned
