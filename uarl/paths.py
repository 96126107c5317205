"""Where every artifact of a profile lives.

``build/<profile>/`` holds the data, checkpoints, logs and executed notebooks of a profile;
figures and tables go to ``figures/`` for the ``paper`` profile and to
``build/<profile>/figures/`` for every other profile (so a smoke run never overwrites the
paper's figures).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BUILD = Path(os.environ.get("UARL_BUILD", ROOT / "build")).absolute()
"""Where builds go (``UARL_BUILD``, relative to the caller's directory, or ``build/``): one absolute
path, which ``uarl.notebook`` hands to the kernel (that runs in ``notebooks/``)."""
PROFILES = ("smoke", "paper")


@dataclass(frozen=True)
class Paths:
    profile: str

    def __post_init__(self) -> None:
        if not self.profile or not str(self.profile).replace("_", "").replace("-", "").isalnum():
            raise ValueError(f"profile={self.profile!r}: must be a non-empty name of letters, digits, '-' or '_'")

    @property
    def root(self) -> Path:
        return BUILD / self.profile

    @property
    def data(self) -> Path:
        return self.root / "data"

    @property
    def imitation(self) -> Path:
        return self.root / "imitation"

    @property
    def mc(self) -> Path:
        return self.root / "mc_dropout"

    @property
    def calibration(self) -> Path:
        return self.root / "calibration"

    @property
    def risk_study(self) -> Path:
        return self.root / "risk_study"

    @property
    def rl(self) -> Path:
        return self.root / "rl"

    @property
    def records(self) -> Path:
        """Committed run records (``uarl.records``): ``results/paper/runs`` for the paper profile."""
        return ROOT / "results" / "paper" / "runs" if self.profile == "paper" else self.root / "results" / "runs"

    @property
    def require_clean(self) -> bool:
        """The paper profile writes only from a committed work tree."""
        return self.profile == "paper"

    @property
    def notebooks(self) -> Path:
        return self.root / "notebooks"

    @property
    def figures(self) -> Path:
        return ROOT / "figures" if self.profile == "paper" else self.root / "figures"


def paths(profile: str) -> Paths:
    return Paths(profile)
