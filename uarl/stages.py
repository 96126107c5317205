"""A notebook's view of the study: the validated parameters, their paths and each stage's artifact."""

from __future__ import annotations

from functools import cached_property

import pandas as pd

from uarl import artifacts, config, pipeline, records
from uarl.artifacts import Artifact, ArtifactError
from uarl.behaviour import identity
from uarl.paths import paths
from uarl.risk.estimators import RiskContext


class Stages:
    """A notebook's view of the study: the validated ``study``, its ``Paths`` and, on first
    access, each upstream artifact (so a notebook asks only for what exists by its turn)."""

    def __init__(self, profile: str, overrides: dict | None = None) -> None:
        self.study = config.load(profile, overrides)  # validated before any work
        self.P = paths(profile)
        self.P.figures.mkdir(parents=True, exist_ok=True)

    @cached_property
    def dataset(self) -> Artifact:
        return pipeline.dataset(self.study, self.P)

    def _built_or_committed(self, kind: str, build):
        """The build's artifact where it is here; else the committed copy for this study's upstream
        parameters (``records.committed_upstream``: another machine's data and weights, verified);
        else the build's, to be made."""
        try:
            built = build()
            if built.is_valid():
                return built
        except ArtifactError:  # no dataset here to name it by
            built = None
        committed = records.committed_upstream(self.study, self.P.records, kind)
        if committed is not None:
            return committed
        return built if built is not None else build()  # raises: which notebook to run first

    @cached_property
    def il(self) -> Artifact:
        return self._built_or_committed("imitation", lambda: pipeline.imitation(self.study, self.P, self.dataset))

    @cached_property
    def perception(self) -> Artifact:
        """The perception network: its committed copy (``results/perception/``) where there is one, so that
        every machine reads the same weights; else the build's (``python -m uarl.perception build``)."""
        built = pipeline.perception(self.study, self.P)
        return records.committed_perception(built) or built

    @cached_property
    def calib(self) -> Artifact:
        return self._built_or_committed("risk_calibration",
                                        lambda: pipeline.calibration(self.study, self.P, self.dataset, self.il))

    @cached_property
    def signal_data(self) -> Artifact | None:
        """The dataset where a risk-study signal reads it (``mahalanobis``: its training states), else None."""
        return self.dataset if "dataset" in pipeline.signal_needs(self.study.risk_study.signals) else None

    def signal_context(self):
        """What the risk study's estimators read (04, 06): the IL networks, the calibration, the dataset where needed."""
        data = self.signal_data
        return RiskContext(il_dir=self.il.dir, calibration_dir=self.calib.dir, dataset_dir=data.dir if data else None,
                           seed=self.study.seed, device=self.study.il.device)

    @cached_property
    def needs(self) -> set[str]:
        """The upstream artifacts the study's runs read ("imitation", "calibration")."""
        return {n for c in self.study.conditions for n in pipeline.input_names(c, self.study.algo.encoder)}

    @cached_property
    def run_calib(self) -> Artifact | None:
        """The calibration where a run reads it, else None (then the runs need neither it nor the dataset:
        a later sitting trains on from the committed IL networks alone)."""
        return self.calib if "calibration" in self.needs else None

    @cached_property
    def runs(self) -> list:
        """Every (condition, seed) run; fails now if an estimator's input artifact is missing or corrupt."""
        return pipeline.specs(self.study, self.P, self.il if "imitation" in self.needs else None, self.run_calib,
                              self.perception if "perception" in self.needs else None)

    @cached_property
    def analysis_runs(self) -> list:
        """The runs whose logs the results read: the build's, where the IL artifact is here
        (each run from its folder or its record); else every run from its committed record
        (``make figures`` on a fresh clone: no build folder needed)."""
        return self.runs if self._inputs_here() else records.recorded_specs(self.study, self.P)

    @cached_property
    def finished_runs(self) -> list:
        """Like ``analysis_runs``, for a study in progress: the runs that are complete, built here or
        recorded (an interim view). A run not recorded yet is left out; a record that is there but does
        not verify is an error naming it."""
        if not self._inputs_here():
            return records.some_recorded_specs(self.study, self.P)  # each one verified
        out = []
        for r in self.runs:
            if r.artifact.is_valid():
                out.append(r)
            elif (d := records.record_dir(r)) is not None and d.exists():
                records.verify(d, r.artifact.key)  # raises: which file of which record
                out.append(r)
        return out

    def _inputs_here(self) -> bool:
        """The runs' upstream artifacts are here (built, or committed beside the records)."""
        try:
            return (("imitation" not in self.needs and "calibration" not in self.needs or self.il.is_valid())
                    and ("calibration" not in self.needs or self.calib.is_valid())
                    and ("perception" not in self.needs or self.perception.is_valid()))
        except ArtifactError:  # not even the dataset is here
            return False

    @cached_property
    def policy_runs(self) -> list:
        """The runs 06_policy_signals drives (``risk_study.policy_conditions`` / ``policy_seeds``)."""
        rs = self.study.risk_study
        return [r for r in self.runs if (rs.policy_conditions is None or r.condition.name in rs.policy_conditions)
                and (rs.policy_seeds is None or r.seed in rs.policy_seeds)]


SECTIONS = {
    "01_data": ("seed", "env", "data"),
    "02_imitation": ("seed", "env", "data", "il"),
    "03_mc_dropout": ("seed", "env", "data", "il", "table1", "calibration"),
    "04_risk_signals": ("seed", "env", "data", "il", "calibration", "risk_study"),
    "06_policy_signals": ("seed", "env", "data", "il", "calibration", "risk_study", "reward", "algo", "run", "conditions"),
}
"""The parameter sections that determine each notebook's published tables."""


def published_table(study, P, notebook: str, filename: str):
    """A table an earlier notebook published (``P.figures``), read only if its manifest
    (``figures/manifests/<notebook>.json``) lists it with this file's hash and was made with this
    study's parameters in every section that determines it, without overrides. Returns
    ``(DataFrame, {"file", "sha256", "notebook"})``; raises ``ArtifactError`` saying why not."""
    path, man_path = P.figures / filename, P.figures / "manifests" / f"{notebook}.json"
    if not path.exists() or not man_path.exists():
        raise ArtifactError(f"{path}: not published (run notebooks/{notebook} first)")
    man = artifacts.read_json(man_path)
    digest = artifacts.sha256_file(path)
    if man.get("figures", {}).get(filename) != digest:
        raise ArtifactError(f"{path}: not the file {man_path.name} lists (written by another run): run notebooks/{notebook} again")
    if man.get("overrides"):
        raise ArtifactError(f"{path}: made with overrides {man['overrides']}: run notebooks/{notebook} with this study's parameters")
    made = config.validate(man["params"], str(man_path), recorded=True)
    differ = [s for s in SECTIONS[notebook] if identity(getattr(made, s)) != identity(getattr(study, s))]
    if differ:
        raise ArtifactError(f"{path}: made with other {differ} parameters: run notebooks/{notebook} with this study's")
    return pd.read_csv(path), {"file": filename, "sha256": digest, "notebook": notebook}
