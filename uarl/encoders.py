"""How an agent sees the road (``algo.encoder``): one registry, declarations only (no torch, no simulator).

Every consumer asks ``get(name)`` what an encoder is instead of matching its name: the configuration (which
options apply), the identities (which artifacts a run reads, which behaviour components make it), the vector
environment (which observation wrappers, ``uarl.rl.envs``), the policy (an MLP on a vector or a CNN on the
image, ``uarl.rl.algos``), the record (whether the final actor travels with it), the evaluation
(``uarl.rl.competence.AgentPolicy``) and the tuning (which agents a study may use).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Encoder:
    name: str
    summary: str
    needs: tuple[str, ...] = ()
    """The upstream artifacts a run reads for it (``uarl.pipeline.input_names``)."""
    components: tuple[str, ...] = ()
    """Behaviour components beside ``encoder.<name>`` that determine what it computes (``uarl.behaviour.rl_run``)."""
    frozen: str | None = None
    """``module:function(spec)`` building the frozen network that turns the frame into the observation (None: none)."""
    affordances: bool = False
    """The observation is an affordance vector + speed (``AffordanceObservation``): ``algo.history`` and
    ``perception.affordances`` apply."""
    simulator: bool = False
    """The affordances are the simulator's own (``SimulatorAffordances``): a reference, never a study's agent."""
    image_policy: bool = False
    """The policy is a CNN on the image itself (stable-baselines3's ``CombinedExtractor``): no MLP actor record, no
    demonstrations (they would store every frame)."""
    options: tuple[str, ...] = ()
    """``algo`` options of this encoder only (set for another one: an error; out of its runs' identity)."""

    @property
    def component(self) -> str:
        return f"encoder.{self.name}"

    @property
    def study_agent(self) -> bool:
        """May a study's condition (or a tuning round's winner) use it."""
        return not self.simulator


ENCODERS: dict[str, Encoder] = {e.name: e for e in (
    Encoder("il_features", "the frozen IL network's pooled features (MLPs on features + speed)", needs=("imitation",),
            components=("il_network",), frozen="uarl.imitation.features:ILFeatures.of",
            options=("encoder_compile", "encoder_dtype")),
    Encoder("cnn", "a CNN on the image trained end to end by the RL losses (the reference)", image_policy=True),
    Encoder("perception", "the perception network's affordances read from the frame + speed", needs=("perception",),
            components=("affordances",), frozen="uarl.perception.model:PerceptionEncoder.of", affordances=True),
    Encoder("privileged", "the simulator's affordances + speed: the upper bound of perception, a reference",
            components=("affordances",), affordances=True, simulator=True),
)}
DEFAULT = "il_features"


def get(name: str) -> Encoder:
    if name not in ENCODERS:
        raise ValueError(f"algo.encoder={name!r} is not an encoder; allowed: {list(ENCODERS)}")
    return ENCODERS[name]


def with_affordances() -> list[str]:
    """The encoders whose observation is an affordance vector (``algo.history`` applies)."""
    return [n for n, e in ENCODERS.items() if e.affordances]


def options_of_one() -> dict[str, str]:
    """``algo`` option -> the one encoder that has it."""
    return {o: e.name for e in ENCODERS.values() for o in e.options}
