"""Where every artifact of a profile lives.

``build/<profile>/`` holds the data, checkpoints, logs and executed notebooks of a profile.
A profile that declares ``publish: true`` in its parameters file (``params/paper.yaml``) writes
its figures and tables to ``figures/`` and its run records to ``results/<profile>/``, and only
from a committed work tree; every other profile writes them under ``build/<profile>/`` (so a
smoke run never overwrites the paper's figures).
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
BUILD = Path(os.environ.get("UARL_BUILD", ROOT / "build")).absolute()
"""Where builds go (``UARL_BUILD``, relative to the caller's directory, or ``build/``): one absolute
path, which ``uarl.notebook`` hands to the kernel (that runs in ``notebooks/``)."""


def _top_level(profile: str) -> dict:
    path = ROOT / "params" / f"{profile}.yaml"
    try:
        text = path.read_text()
    except FileNotFoundError:
        return {}
    return dict(_parsed(text))  # a copy: the cached parse stays as read


@functools.lru_cache(maxsize=32)
def _parsed(text: str) -> dict:
    """A parameters file's top level, parsed once per content (07 asked 343 times per study at paper:
    30 s of PyYAML)."""
    try:
        spec = yaml.safe_load(text) or {}
    except yaml.YAMLError:
        return {}
    return spec if isinstance(spec, dict) else {}


def publishes(profile: str) -> bool:
    """The profile's declared ``publish`` (its parameters file's top-level key; False without one)."""
    return _top_level(profile).get("publish") is True


def figures_dir(profile: str) -> Path:
    """Where a publishing profile's figures go: its ``figures_dir`` (relative to the repository), else ``figures/``."""
    return ROOT / str(_top_level(profile).get("figures_dir") or "figures")


@dataclass(frozen=True)
class Paths:
    profile: str

    def __post_init__(self) -> None:
        if not self.profile or not str(self.profile).replace("_", "").replace("-", "").isalnum():
            raise ValueError(f"profile={self.profile!r}: must be a non-empty name of letters, digits, '-' or '_'")

    @property
    def publish(self) -> bool:
        """Figures to ``figures/`` (or the profile's ``figures_dir``), records to ``results/<profile>/``, only
        from a clean tree."""
        return publishes(self.profile)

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
        """Committed run records (``uarl.records``): ``results/<profile>/runs`` for a publishing profile."""
        return ROOT / "results" / self.profile / "runs" if self.publish else self.root / "results" / "runs"

    @property
    def require_clean(self) -> bool:
        """A publishing profile writes only from a committed work tree."""
        return self.publish

    @property
    def notebooks(self) -> Path:
        return self.root / "notebooks"

    @property
    def figures(self) -> Path:
        return figures_dir(self.profile) if self.publish else self.root / "figures"


def paths(profile: str) -> Paths:
    return Paths(profile)
