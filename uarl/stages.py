"""A notebook's view of the study: the validated parameters, their paths and each stage's artifact."""

from __future__ import annotations

from functools import cached_property

from uarl import pipeline
from uarl.artifacts import Artifact


class Stages:
    """A notebook's view of the study: the validated ``study``, its ``Paths`` and, on first
    access, each upstream artifact (so a notebook asks only for what exists by its turn)."""

    def __init__(self, profile: str, overrides: dict | None = None) -> None:
        from uarl import config
        from uarl.paths import paths

        self.study = config.load(profile, overrides)  # validated before any work
        self.P = paths(profile)
        self.P.figures.mkdir(parents=True, exist_ok=True)

    @cached_property
    def dataset(self) -> Artifact:
        return pipeline.dataset(self.study, self.P)

    @cached_property
    def il(self) -> Artifact:
        return pipeline.imitation(self.study, self.P, self.dataset)

    @cached_property
    def calib(self) -> Artifact:
        return pipeline.calibration(self.study, self.P, self.dataset, self.il)

    @cached_property
    def runs(self) -> list:
        """Every (condition, seed) run; fails now if an estimator's input artifact is missing or corrupt."""
        return pipeline.specs(self.study, self.P, self.il, self.calib)

    @cached_property
    def analysis_runs(self) -> list:
        """The runs whose logs the results read: the build's, where the IL artifact is here
        (each run from its folder or its record); else every run from its committed record
        (``make figures`` on a fresh clone: no build folder needed)."""
        from uarl import records
        from uarl.artifacts import ArtifactError

        try:
            built = self.il.is_valid() and self.calib.is_valid()
        except ArtifactError:  # not even the dataset is here
            built = False
        return self.runs if built else records.recorded_specs(self.study, self.P)

    @cached_property
    def policy_runs(self) -> list:
        """The runs 06_policy_signals drives (``risk_study.policy_conditions`` / ``policy_seeds``)."""
        rs = self.study.risk_study
        return [r for r in self.runs if (rs.policy_conditions is None or r.condition.name in rs.policy_conditions)
                and (rs.policy_seeds is None or r.seed in rs.policy_seeds)]
