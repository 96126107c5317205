"""The study's analysis, read from its protocol (``results.protocol``).

A protocol is a declaration (``PROTOCOLS``): which runs it reads, the analyses it runs in order
(``Section``: a title, what it says to the reader, what it computes and writes under ``figures/``),
the claims its ledger holds, how its verdicts are marked while seeds are short, and which answer
``answer.md`` holds. ``exploratory`` is the first study's (no pre-registration); ``registered`` a
pre-registered edition's: every analysis of ``exploratory``, then the pre-registered ones
(superiority and TOST on the conservative interval, the fitted dose-response, the positive
control, the secondary family, the doses on the agents' own states, deployment and the mechanism).

``Analysis`` carries one study's data and every intermediate result, each computed once, when a
section first needs it (``functools.cached_property``): so a section reads what it needs by name,
whatever the order, and a protocol is only its list. Notebook 07 loops over ``Analysis.sections``
and shows what each returns; a new protocol is a new entry of ``PROTOCOLS``, not a branch.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Callable

import pandas as pd

from uarl import artifacts, records, stages
from uarl.analysis import answer, conditions, deployment, dose, effects, ledger, mechanism, metrics, prereg
from uarl.analysis.sections import CLAIMS, SECTIONS, Section
from uarl.risk.estimators import REGISTRY
from uarl.rl import logs


@dataclass(frozen=True)
class Protocol:
    """What a protocol declares (``PROTOCOLS``)."""

    name: str
    runs: str
    """The ``uarl.stages.Stages`` property whose runs it reads: ``analysis_runs`` (every run, built or recorded)
    or ``finished_runs`` (those complete so far: a study in progress, an interim view)."""
    sections: tuple[str, ...]
    """The analyses in order (names of ``SECTIONS``)."""
    claims: tuple[str, ...]
    """The claims of the study's runs in the ledger (names of ``CLAIMS``), after those of the tables of 01-03."""
    imbalance: Callable
    """The claim on the data's imbalance (``uarl.analysis.ledger``)."""
    marks: Callable[["Analysis", list], list]
    """The ledger's rows marked while the study is short of its seeds (and, registered, not the registered protocol)."""
    answer: Callable[["Analysis"], str]
    """``answer.md``'s text."""
    fitted_dose: bool = False
    """The trade-off figure draws the fitted dose-response model (``dose_model``) beside the interpolation."""


def _information_free(condition) -> bool:
    """A condition whose penalty carries no information (its estimator's declared role is ``dose``: ``constant``)."""
    return condition.risk is not None and REGISTRY[condition.risk.estimator].role == "dose"


class Analysis:
    """One study's analysis under its protocol: ``Analysis(Stages(profile, overrides), profile, overrides)``."""

    def __init__(self, S: stages.Stages, profile: str, overrides: dict | None = None) -> None:
        self.S, self.profile, self.overrides = S, profile, dict(overrides or {})
        self.study, self.P = S.study, S.P
        self.R = self.study.results
        if self.R.protocol not in PROTOCOLS:
            raise ValueError(f"results.protocol={self.R.protocol!r}: allowed {sorted(PROTOCOLS)}")
        self.protocol = PROTOCOLS[self.R.protocol]
        # each run from its build folder or its committed record, verified (finished_runs: a study in progress, the
        # runs finished so far: an interim view, every verdict says how many of its seeds it has)
        self.runs = getattr(S, self.protocol.runs)
        self.episodes, self.collisions = logs.load_logs(self.runs)
        self.run_manifests = [artifacts.read_json(records.source(r) / "manifest.json") for r in self.runs]
        self.steps = logs.load_steps(self.runs)
        self.conditions = [c.name for c in self.study.conditions]
        self.ref = self.R.compare_to
        self.built = all(r.artifact.is_valid() for r in self.runs)
        self.by_name = {c.name: c for c in self.study.conditions}
        self.tables_read: list[dict] = []
        self.figures = self.P.figures

    @property
    def sections(self) -> list[Section]:
        """The protocol's analyses, in order."""
        return [SECTIONS[n] for n in self.protocol.sections]

    def describe(self) -> str:
        study = self.study
        return (f"{len(self.runs)} runs ({len(self.conditions)} conditions x {len(study.run.seeds)} seeds, "
                f"{study.run.total_steps:,} steps each), {len(self.episodes):,} episodes, {len(self.collisions):,} collisions, "
                f"{len(self.steps):,} steps; " + ("every run built here" if self.built else "read from the committed records")
                + f"; protocol {self.protocol.name}: {len(self.protocol.sections)} analyses")

    def show(self, section: Section) -> list:
        """Run ``section`` and show its title, its text and what it returns (a notebook's display; print elsewhere)."""
        import matplotlib.pyplot as plt
        from IPython.display import Markdown, display

        display(Markdown(f"## {section.title}\n\n{section.text}"))
        out = section.run(self)
        for o in out:
            if isinstance(o, str):
                print(o)
            elif isinstance(o, plt.Figure):
                display(o)
                plt.close(o)
            else:
                display(o)
        return out

    def write(self, table: pd.DataFrame, name: str) -> None:
        artifacts.write_table(table, self.figures, name)

    # ---- the data every section reads, computed once ------------------------------------------
    @cached_property
    def per_seed(self) -> pd.DataFrame:
        return metrics.per_seed_metrics(self.steps, self.study.algo.learning_starts)

    @cached_property
    def summary(self) -> pd.DataFrame:
        return effects.summary(self.per_seed, "all", self.R.n_boot, self.study.seed)

    @cached_property
    def matched(self) -> dict:
        """The constant (information-free control) of each condition's ``l_risk``."""
        return {c.name: conditions.matched_constant(self.study.conditions, c.name) for c in self.study.conditions}

    @cached_property
    def comp(self) -> pd.DataFrame:
        """Every condition against the baseline and against its information-free control, every window."""
        pairs = []
        for c in self.study.conditions:
            if c.name != self.ref:
                pairs.append((c.name, self.ref))
            if self.matched[c.name] and c.risk is not None and not _information_free(c):
                pairs.append((c.name, self.matched[c.name]))
        return pd.concat([effects.comparisons(self.per_seed, pairs, w, self.R.n_boot, self.study.seed) for w in metrics.WINDOWS],
                         ignore_index=True)

    @cached_property
    def dose_conditions(self) -> list[str]:
        """The pure speed penalty's conditions in order of dose (``uarl.analysis.conditions.dose_response``)."""
        return conditions.dose_response(self.study.conditions)

    @cached_property
    def signals(self) -> list[str]:
        return [c.name for c in self.study.conditions if c.risk is not None and not _information_free(c)]

    @cached_property
    def front(self) -> pd.DataFrame:
        return pd.concat([dose.frontier(self.per_seed, self.signals, self.dose_conditions, w, n_boot=self.R.n_boot, seed=self.study.seed)
                          for w in metrics.WINDOWS], ignore_index=True)

    @cached_property
    def model(self) -> pd.DataFrame:
        """The speed penalty's dose-response as a fitted model (``uarl.analysis.dose.dose_model``)."""
        return pd.concat([dose.dose_model(self.per_seed, self.signals, self.dose_conditions, x, "damage_per_km", n_boot=min(self.R.n_boot, 2000),
                                          seed=self.study.seed) for x in ("mean_speed", "distance_per_episode")], ignore_index=True)

    @cached_property
    def fit_check(self) -> pd.DataFrame:
        return dose.dose_fit_check(self.per_seed, self.dose_conditions)

    @cached_property
    def adjusted(self) -> list[dict]:
        model = self.model
        slope = pd.to_numeric(model.loc[model["x"] == "mean_speed", "b"], errors="coerce").dropna() if "b" in model else []
        return [dose.speed_adjusted(self.per_seed, t, self.matched[t], float(slope.iloc[0]))
                for t in self.signals if len(slope) and self.matched[t]]

    @cached_property
    def treatment(self) -> str | None:
        return self.R.primary_treatment or next((c.name for c in self.study.conditions if c.kind == "treatment"), None)

    @cached_property
    def constant(self) -> str | None:
        return conditions.matched_constant(self.study.conditions, self.treatment) if self.treatment else None

    @cached_property
    def exploratory_answer(self) -> str:
        """The primary comparison and each signal against the speed penalty's curve, in words."""
        R, by_name = self.R, self.by_name
        others = ([c for c in self.signals if c != R.primary_treatment and by_name[c].l_risk == by_name[R.primary_treatment].l_risk]
                  if R.primary_treatment else [])
        return answer.exploratory_lines(self.comp, self.front, R.primary_treatment, R.primary_controls, others)

    @cached_property
    def prereg_state(self) -> tuple[str, bool]:
        """(the protocol's state in words, whether these parameters render to the committed protocol)."""
        return prereg.protocol_state(self.study, self.P, self.profile, self.run_manifests)

    @cached_property
    def primaries(self) -> list[dict]:
        R = self.R
        return [effects.primary(self.per_seed, R.primary_treatment, c, self.study.prereg, n_boot=R.n_boot, seed=self.study.seed)
                for c in R.primary_controls] if R.primary_treatment else []

    @cached_property
    def secondary(self) -> pd.DataFrame:
        p = self.study.prereg
        return effects.secondary(self.per_seed, p.secondary, alpha=p.alpha, n_boot=self.R.n_boot, seed=self.study.seed)

    @cached_property
    def positive_control(self) -> tuple[pd.DataFrame, list[str]]:
        return dose.positive_control(self.per_seed, self.study.conditions, self.model, self.front, self.matched, self.study.prereg,
                                     self.R.n_boot, self.study.seed)

    @cached_property
    def doses(self) -> pd.DataFrame:
        return dose.on_policy_dose(self.steps, self.study.algo.learning_starts)

    @cached_property
    def deployed(self) -> tuple[pd.DataFrame | None, pd.DataFrame | None]:
        """(per run and map, per condition and map) of the final policies; (None, None) without evaluations."""
        evals = logs.load_evaluations(self.runs)
        if evals is None:
            return None, None
        return deployment.deployment(evals, self.study.env.train_maps, self.study.prereg.competence_gate)

    @cached_property
    def mech(self) -> tuple[pd.DataFrame, pd.DataFrame | None]:
        per = mechanism.mechanism(self.steps, [c for c in self.study.conditions if c.risk is not None], self.R.mechanism_k)
        return per, (mechanism.mechanism_summary(per) if len(per) else None)

    @cached_property
    def registered_answer(self) -> str:
        state, _ = self.prereg_state
        per_run, deploy = self.deployed
        interp = [t for t in self.exploratory_answer.splitlines() if t.startswith("collision damage per km of")]
        return answer.registered(study=self.study, primaries=self.primaries, model=self.model, pc_lines=self.positive_control[1],
                                 second=self.secondary, doses=self.doses, deploy=deploy, per_run_deploy=per_run,
                                 mech=self.mech[1], prereg_state=state, interp_lines=interp,
                                 planned=prereg.planned_seeds(self.study),
                                 fit_lines=dose.fit_check_lines(self.fit_check, self.adjusted))

    @cached_property
    def ledger(self) -> list[dict]:
        """The claims ledger: the tables of 01-03 (each only as published with this study's parameters), then the
        protocol's claims of the study's runs, marked as the protocol says."""
        rows = []
        for nb, name, fn in (("03_mc_dropout", "table1_mc_dropout.csv", ledger.table1_claims),
                             ("02_imitation", "il_metrics.csv", ledger.il_claims),
                             ("01_data", "data_counts.csv", lambda t, s: [self.protocol.imbalance(t, s)])):
            try:  # only a table published with this study's parameters (its notebook's manifest, verified)
                table, read = stages.published_table(self.study, self.P, nb, name)
            except artifacts.ArtifactError as e:
                print(f"claims from {name} left out: {e}")
                continue
            rows += fn(table, f"figures/{name}")
            self.tables_read.append(read)
        if self.treatment:
            for c in self.protocol.claims:
                rows += CLAIMS[c](self)
        return self.protocol.marks(self, rows)


# --------------------------------------------------------------------------------------
# The marks, the answers and the protocols
# --------------------------------------------------------------------------------------
def _exploratory_marks(A: Analysis, rows: list[dict]) -> list[dict]:
    return ledger.mark_interim(rows, len(A.study.run.seeds), 10)  # the protocol's >= 10 paired seeds


def _registered_marks(A: Analysis, rows: list[dict]) -> list[dict]:
    t = A.treatment
    if not t:
        return _exploratory_marks(A, rows)
    study = A.study
    have = int(A.per_seed.loc[A.per_seed["condition"] == t, "seed"].nunique())
    rows = ledger.mark_interim(rows, have, len(study.seeds_of(A.by_name[t])))  # interim until the treatment has its seeds
    if have >= len(study.seeds_of(A.by_name[t])):  # the treatment complete, another condition short: said too
        rows = ledger.mark_short(rows, A.per_seed.groupby("condition")["seed"].nunique().to_dict(),
                                 {c.name: len(study.seeds_of(c)) for c in study.conditions})
    state, registered = A.prereg_state
    if study.prereg.required and not registered:  # another analysis than the registered one: every verdict says so
        rows = ledger.mark_not_final(rows, state)
    return rows


EXPLORATORY_SECTIONS = ("flatness", "learned", "per_seed", "comparisons", "headline", "primary", "tradeoff", "frontier",
                        "answer", "fig4", "speed_bins", "learning_curves", "examples", "ledger", "cost", "manifest")

PROTOCOLS: dict[str, Protocol] = {p.name: p for p in (
    Protocol("exploratory", runs="analysis_runs", sections=EXPLORATORY_SECTIONS,
             claims=("headline", "frontier", "speed_share", "variance_rise", "low_variance"),
             imbalance=ledger.imbalance_claim, marks=_exploratory_marks,
             answer=lambda A: answer.exploratory_text(A.exploratory_answer)),
    Protocol("registered", runs="finished_runs",
             sections=("flatness", "learned", "per_seed", "comparisons", "headline", "primary", "dose_model", "tradeoff",
                       "frontier", "protocol_state", "secondary", "positive_control", "on_policy_dose", "deployment",
                       "mechanism", "answer", "fig4", "speed_bins", "learning_curves", "examples", "ledger", "claims_changed",
                       "cost", "manifest"),
             claims=("registered_headline", "frontier_model", "relative_bins", "variance_rise_at_gap", "low_variance_share"),
             imbalance=ledger.imbalance_by_construction_claim, marks=_registered_marks,
             answer=lambda A: A.registered_answer, fitted_dose=True),
)}
"""The protocols (``results.protocol``), each a declaration of its analyses, claims, marks and answer."""
