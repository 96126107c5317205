"""Generic helpers every part of the study uses: where torch computes, seeding, process hygiene.

They live here, not in the domain modules that first needed them, so that the RL runs, the risk estimators
and the data collection import them from one place (torch is imported only by the functions that need it).
"""

from __future__ import annotations

import ctypes
import os
import random
import signal
import sys

import numpy as np


def device(prefer: str = "auto"):
    """CUDA when present (or asked for), else CPU (a ``torch.device``)."""
    import torch

    if prefer == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(prefer)


def seed_everything(seed: int) -> None:
    """Python's, numpy's global and torch's generators, from one seed."""
    import torch

    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def die_with_parent() -> None:
    """Worker initializer: the kernel kills this process when its parent dies (Linux), so a
    killed notebook never leaves collection or training workers behind."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        if os.getppid() == 1:  # the parent died before prctl took effect
            os._exit(1)
