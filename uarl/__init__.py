"""uarl: uncertainty-aware reinforcement learning for vehicle navigation (a study)."""

import os as _os

from uarl import paths as _paths
from uarl.scenario import register

# inductor (torch.compile) makes its default cache folder in the system's /tmp when its config is first imported,
# wherever that happens: its folder is the build's unless the user named one (uarl.imitation.model.inductor_cache_in_build)
_os.environ.setdefault("TORCHINDUCTOR_CACHE_DIR", str(_paths.BUILD / "torchinductor"))

register()  # uarl/Town-v0 with gymnasium; the simulator (highway-env, pygame) loads at the first gym.make

__version__ = "0.1.0"
