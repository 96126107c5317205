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
# # 07 · Results: the controlled study
#
# Paper §IV-B, with the controls the paper did not run. Does penalising speed where the IL
# network is uncertain make training collisions slower than **a speed penalty that carries
# no information** (`constant`: the same `l_risk`, g fixed at the calibrated mean of the
# uncertainty-aware g)? The pure speed penalty's dose-response (`constant` at several
# `l_risk`, the baseline at 0) maps what slowing down alone buys; `untrained` (the variance
# of a random network, rescaled) is an architecture-only control; `oracle` (privileged time to
# collision) a positive control.
#
# Reads only the runs' logs (from `build/` or from their committed records under
# `results/<profile>/runs/`): `make figures` rebuilds every number here without training.
# Statistics on per-seed values (seed k of every condition shares its warm-up actions,
# traffic and starts): IQM with bootstrap 95% CIs over seeds, paired differences with
# bootstrap CIs, exact paired permutation tests, probability of improvement (`uarl.analysis.effects`).
# The primary comparison was fixed in the parameters before the runs
# (`results.primary_treatment` vs `results.primary_controls`, mean collision speed, all of
# training).
#
# **What is analysed is the protocol's declaration** (`results.protocol`; `uarl.analysis.protocol`):
# `exploratory` (the first study) or `registered` (a pre-registered edition: the same analyses, then
# superiority and TOST on the conservative interval, the fitted dose-response, the positive control,
# the secondary family, the doses on the agents' own states, deployment and the mechanism, each
# named in its committed `prereg.md`). Each section below is one declared analysis: its title, what
# it computes, what it writes under `figures/`. A new protocol is a new declaration, not a branch here.

# %% tags=["parameters"]
profile = "smoke"
overrides = {}

# %%
from uarl import stages
from uarl.analysis.protocol import Analysis

S = stages.Stages(profile, overrides)  # the validated study
A = Analysis(S, profile, overrides)  # its runs (from the build or their verified records) under its protocol
print(A.describe())

# %% [markdown]
# ## The analyses the protocol declares, in order

# %%
for section in A.sections:
    A.show(section)
