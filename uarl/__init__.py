"""uarl: uncertainty-aware reinforcement learning for vehicle navigation (a study)."""

from uarl import sim  # noqa: F401  (registers uarl/Town-v0 with gymnasium)

__version__ = "0.1.0"
