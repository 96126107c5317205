"""uarl: uncertainty-aware reinforcement learning for vehicle navigation (a study)."""

from uarl.scenario import register

register()  # uarl/Town-v0 with gymnasium; the simulator (highway-env, pygame) loads at the first gym.make

__version__ = "0.1.0"
