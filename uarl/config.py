"""One validated configuration of the whole study, one source of defaults.

A profile (``params/<profile>.yaml``) holds the values that differ from the defaults
declared here, section by section::

    seed: 0
    env:      {train_maps: [track, oval], heldout_map: large, image_size: 64, ...}
    data:     {episodes_per_map: 40, duration: 40.0, ...}
    il:       {width: 32, max_epochs: 25, ensemble_size: 5, ...}
    table1:   {...}          # 03_mc_dropout
    calibration: {...}       # the mc_dropout reference g of the placebo estimators
    risk_study: {...}        # 04_risk_signals
    reward:   {l_task: 1.0, l_coll: 0.1}
    algo:     {name: ddpg, learning_rate: 1e-4, buffer_size: 20000, ...}
    run:      {total_steps: 12000, seeds: [0, 1, 2], ...}
    conditions:
      - {name: baseline}
      - {name: uncertainty_aware, l_risk: 0.02, risk: {estimator: mc_dropout, params: {p: 0.3, N: 20}}}
    results:  {compare_to: baseline, n_boot: 10000}

Every field is typed and documented where it is declared. Unknown keys are errors at
every level (a misspelt name never silently falls back to a default); numbers are
finite, booleans are not numbers, integers are integers. Overrides (``-p NAME VALUE`` of
``python -m uarl.notebook``) use dotted names (``algo.buffer_size``) and are validated
like the file. Every error names the file, the parameter, the value and what is allowed,
before any work starts.
"""

from __future__ import annotations

import re
import typing
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from uarl import algorithms, encoders
from uarl.artifacts import canonical
from uarl.behaviour import (fields_identity, identity,  # noqa: F401 - options added after records exist (see uarl.behaviour)
                            neutral, neutral_old)
from uarl.imitation import MC_N, MC_P, PAPER_CONFIGS
from uarl.numbers import DropoutP, Int, NonNegInt, NonNegReal, PosInt, PosReal, Prob, Real
from uarl.paths import ROOT
from uarl.precision import resolve_dtype
from uarl.scenario import MAP_NAMES, MIN_IMAGE_SIZE, SCENARIO

PARAMS = ROOT / "params"

EDITION2_NUMERICS = {"algo": {"encoder_compile": False, "encoder_dtype": "float32"}, "run": {"risk_schedule": "episode"},
                     "calibration": {"estimator": "mc_dropout"}}
"""The numerics of every profile up to the second edition (the defaults before the fast
path the default): each committed profile pins them in its params file (a test checks it), so their
runs keep their behaviour and their keys. Aware conditions name their estimator themselves."""


class ConfigError(ValueError):
    """A bad parameter: the message names the file, the parameter and the allowed values."""


MapName = Literal[MAP_NAMES]  # type: ignore[valid-type]
Device = Literal["auto", "cpu", "cuda"]
Name = Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]*$")]


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# --------------------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------------------
class EnvConfig(Section):
    """The scenario shared by every stage."""

    train_maps: tuple[MapName, ...] = ("track", "oval")
    """Maps the IL network trains on and RL drives; every one is driven."""
    heldout_map: MapName = "large"
    """Map for evaluation only (IL evaluation set, risk-signal study); never trained on."""
    image_size: Annotated[Int, Field(ge=MIN_IMAGE_SIZE)] = 64
    """Camera side in pixels."""
    max_distance: PosReal = SCENARIO["max_distance"]
    """Episode distance limit in metres along the road."""
    other_vehicles: NonNegInt = SCENARIO["other_vehicles"]
    """IDM/MOBIL vehicles besides the ego."""
    obstacles: NonNegInt = SCENARIO["obstacles"]
    """Parked cars standing in a lane."""
    waypoint_tolerance: PosReal = SCENARIO["waypoint_tolerance"]
    """A waypoint counts when passed within this distance of the lane centre (m)."""
    obstacle_min_gap: PosReal = neutral(SCENARIO["obstacle_min_gap"])
    """Parked cars stand at least this far (m) from each other and from the ego's start (the
    smoke profile puts them close, so that tiny runs collide and every figure path runs)."""

    @model_validator(mode="after")
    def _maps(self) -> "EnvConfig":
        if not self.train_maps:
            raise ValueError("train_maps: give at least one map")
        if len(set(self.train_maps)) != len(self.train_maps):
            raise ValueError(f"train_maps={list(self.train_maps)}: each map once")
        if self.heldout_map in self.train_maps:
            raise ValueError(f"heldout_map={self.heldout_map!r} is also in train_maps={list(self.train_maps)}: it must be held out")
        return self

    @property
    def all_maps(self) -> tuple[str, ...]:
        return tuple(self.train_maps) + (self.heldout_map,)

    def env_kwargs(self, duration: float) -> dict:
        """The scenario's keys of ``uarl/Town-v0`` (options at their neutral value left to the env's same default)."""
        mine = identity(self)
        return {"duration": float(duration), **{k: mine[k] for k in SCENARIO if k in mine and k != "duration"}}


class DataConfig(Section):
    """Expert demonstrations (01_data) and the paper's balancing."""

    episodes_per_map: PosInt = 40
    """Expert episodes on every map (training maps and the held-out map)."""
    duration: PosReal = SCENARIO["duration"]
    """Episode time limit in seconds."""
    T_straight: Annotated[Real, Field(ge=0, lt=1)] = 0.05
    """|steering| <= T_straight is 'straight'."""
    p_straight: Prob = 0.4
    """Probability of keeping a straight sample."""
    workers: NonNegInt = 0
    """Processes collecting in parallel (0: one per core); does not change the data."""


class ILConfig(Section):
    """The IL network and its training (02_imitation)."""

    dropout: DropoutP = 0.3
    """Dropout rate during training (MC evaluation may use another, Table I)."""
    width: PosInt = 32
    """Channels of the first ResNet stage (64 is ResNet18; 32 halves every stage: CPU budget)."""
    huber_delta: PosReal = 1.0
    lr: PosReal = 1e-3
    weight_decay: NonNegReal = 1e-5
    batch_size: PosInt = 128
    max_epochs: PosInt = 20
    patience: PosInt = 4
    """Stop after this many epochs without a better validation loss."""
    val_fraction: Annotated[Real, Field(gt=0, lt=1)] = 0.2
    """Fraction of the training maps' episodes held out for validation."""
    flip: bool = True
    """Augment with mirrored images and negated steering (p = 0.5 per sample)."""
    ensemble_size: PosInt = 5
    """Networks trained with seeds seed, seed+1, ... on the same split (member 0 is the IL network)."""
    workers: NonNegInt = 0
    """Members trained at a time, one torch thread each (0: one per core); does not change the networks."""
    device: Device = "auto"


class PerceptionConfig(Section):
    """The perception network (``uarl.perception``): noise-injected expert rollouts, labelled by the
    simulator, and a small CNN trained on them; the agent with ``algo.encoder: perception`` observes its
    predictions and its speed."""

    episodes_per_map: PosInt = 40
    """Noisy expert episodes on every training map (train and validation episodes)."""
    heldout_episodes: PosInt = 10
    """Episodes on the held-out map: scored, never trained on."""
    duration: PosReal = SCENARIO["duration"]
    noise: tuple[NonNegReal, ...] = (0.0, 0.1, 0.2, 0.3)
    """Stationary sd of the AR(1) noise added to the expert's throttle and steering (action units);
    episode e drives with ``noise[e % len(noise)]`` (DART)."""
    rho: Annotated[Real, Field(ge=0, lt=1)] = 0.9
    """Step-to-step correlation of that noise (0.9 at 5 Hz: drifts that last ~2 s)."""
    width: PosInt = 32
    """Channels of the first convolution (then 2x, 2x, 4x)."""
    epochs: PosInt = 25
    batch_size: PosInt = 128
    learning_rate: PosReal = 1e-3
    val_fraction: Annotated[Real, Field(gt=0, lt=1)] = 0.2
    workers: NonNegInt = 0
    """Processes collecting the rollouts (0: one per core); does not change the data."""
    threads: NonNegInt = 0
    """Torch threads while training (0: torch's default); does not change what is computed beyond rounding."""
    device: Device = "auto"
    affordances: Literal["ego", "lane", "lane_view"] = neutral("ego")
    """The affordance set the network reads (``uarl.scenario.affordances.SETS``), and the one the privileged
    reference observes. ``ego``: objects in the ego's frame (every record before the lane-frame set); ``lane``:
    objects in the lane's frame (distance along the road, offset from the ego's lane), the in-path gap the
    nearest object in the ego's lane along it; ``lane_view``: ``lane`` within the camera's view (the in-lane gap
    and the objects at most 28 m ahead, objects listed from alongside in their order along the road)."""

    @model_validator(mode="after")
    def _noise(self) -> "PerceptionConfig":
        if not self.noise:
            raise ValueError("noise: give at least one noise level")
        return self


class MCPair(Section):
    p: DropoutP
    N: Annotated[Int, Field(ge=2)]
    """An unbiased variance needs at least 2 MC samples."""


class Table1Config(Section):
    """MC-dropout evaluation (03_mc_dropout)."""

    configs: tuple[MCPair, ...] = tuple(MCPair(p=p, N=n) for p, n in PAPER_CONFIGS)
    fig3: MCPair = MCPair(p=MC_P, N=MC_N)
    max_eval_samples: PosInt = 2000
    max_val_samples: PosInt = 1000


class CalibrationConfig(Section):
    """The reference g of the placebos: the MC estimator's g on the IL validation states."""

    estimator: Literal["mc_dropout", "mc_dropout_fast"] = neutral("mc_dropout_fast", old="mc_dropout")
    """Which forward computes the bank: the default aware condition's (``mc_dropout_fast``, so that the
    placebos are calibrated with the same forward), or the paper's ``mc_dropout`` (every profile up to the
    second edition pins it: ``EDITION2_NUMERICS``)."""
    dtype: Literal["auto", "bfloat16", "float32"] = "auto"
    """``estimator: mc_dropout_fast``: its convolutions' precision, as the default aware condition's
    (``auto``: bf16 where this machine has bf16 units, else float32; ``uarl.precision.resolve_dtype``,
    resolved here). ``mc_dropout`` computes in float32 and leaves this out of its identity."""
    p: DropoutP = MC_P
    N: Annotated[Int, Field(ge=2)] = MC_N
    max_states: PosInt = 1000
    """Validation states (drawn with the study seed) whose g form the bank."""

    @model_validator(mode="after")
    def _precision(self) -> "CalibrationConfig":
        from uarl.risk.estimators import REGISTRY

        precisions = REGISTRY[self.estimator].precisions
        if len(precisions) == 1:  # it computes in one precision: auto is that one, and it stays out of the identity
            if self.dtype not in ("auto", *precisions):
                others = sorted(n for n, e in REGISTRY.items() if self.dtype in e.precisions)
                raise ValueError(f"dtype={self.dtype!r} is an option of estimator {', '.join(map(repr, others))} only "
                                 f"({self.estimator} computes in {precisions[0]}); allowed with {self.estimator}: auto, {precisions[0]}")
            object.__setattr__(self, "dtype", precisions[0])
        else:
            object.__setattr__(self, "dtype", resolve_dtype(self.dtype))
        return self

    def __identity__(self) -> dict:
        from uarl.risk.estimators import REGISTRY

        return fields_identity(self, exclude={"dtype"} if len(REGISTRY[self.estimator].precisions) == 1 else set())


class RiskSpec(Section):
    """A risk estimator by name with its parameters (see ``uarl.risk.estimators.REGISTRY``)."""

    estimator: str
    params: dict[str, Any] = {}

    @model_validator(mode="after")
    def _known(self) -> "RiskSpec":
        from uarl.risk.estimators import REGISTRY

        if self.estimator not in REGISTRY:
            raise ValueError(f"estimator={self.estimator!r} is not a risk estimator; allowed: {sorted(REGISTRY)}")
        model = REGISTRY[self.estimator].Params
        try:
            checked = model(**self.params)
        except ValidationError as e:
            raise ValueError(f"estimator {self.estimator!r}: " + "; ".join(_describe(err) for err in e.errors())) from None
        object.__setattr__(self, "params", checked.model_dump())
        return self

    def __identity__(self) -> dict:
        """In an identity: the estimator and its parameters without options at their neutral value."""
        from uarl.risk.estimators import REGISTRY

        return {"estimator": self.estimator, "params": identity(REGISTRY[self.estimator].Params(**self.params))}


Role = Literal["control", "treatment", "placebo", "dose", "positive_control"]


class Condition(Section):
    """One arm of the RL study: a name, a risk estimator and its coefficient, and its role."""

    name: Name
    risk: RiskSpec | None = None
    l_risk: NonNegReal = 0.0
    role: Role | None = None
    """What the condition is for in the analysis: ``control`` (no risk term), ``treatment`` (the
    signal under test), ``dose`` (an information-free speed penalty: the trade-off curve),
    ``placebo`` (a state-dependent signal without information) or ``positive_control`` (an
    informative signal). None: the estimator's declared role (``uarl.risk.estimators``). Never part of a
    run's identity: it changes the reading, not the run."""
    seeds: tuple[NonNegInt, ...] | None = None
    """This condition's seeds (None: ``run.seeds``): the second edition runs its primary pair and
    positive control on more seeds than the other conditions. Never part of a run's identity (a
    run's own seed is)."""

    @property
    def kind(self) -> str:
        """The declared role, or the estimator's."""
        if self.role is not None:
            return self.role
        if self.risk is None:
            return "control"
        from uarl.risk.estimators import REGISTRY

        return REGISTRY[self.risk.estimator].role

    def __identity__(self) -> dict:
        return {"name": self.name, "risk": identity(self.risk), "l_risk": self.l_risk}

    @model_validator(mode="after")
    def _consistent(self) -> "Condition":
        if (self.risk is None) != (self.l_risk == 0):
            raise ValueError(f"condition {self.name!r}: l_risk={self.l_risk} with risk={self.risk and self.risk.estimator!r}; "
                             "give both (l_risk > 0 and an estimator) or neither")
        if self.risk is not None:
            from uarl.risk.estimators import REGISTRY

            if not REGISTRY[self.risk.estimator].in_rl:
                allowed = sorted(n for n, e in REGISTRY.items() if e.in_rl)
                raise ValueError(f"condition {self.name!r}: estimator {self.risk.estimator!r} is a risk-study signal "
                                 f"(risk_study.signals), not yet an RL condition's; allowed: {allowed}")
        return self


class RewardConfig(Section):
    l_task: NonNegReal = 1.0
    l_coll: NonNegReal = 0.1


EncoderName = Literal[tuple(encoders.ENCODERS)]  # type: ignore[valid-type] - the registry's names (uarl.encoders)
AlgoName = Literal[tuple(algorithms.ALGORITHMS)]  # type: ignore[valid-type] - the registry's names (uarl.algorithms)


class LagrangianConfig(Section):
    """A constrained agent (``algo.lagrangian``; ``uarl.rl.lagrangian``): the collision cost (``info["cost"]``,
    v_impact^2 on a collision) is a constraint with a budget, its weight in the reward a multiplier adapted
    during training (Lagrangian, with the PID terms of Stooke et al. 2020 where set)."""

    budget: NonNegReal
    """The allowed collision damage per km driven (the sum of v_impact^2 over the window's episodes per km)."""
    lr: PosReal = 0.001
    """The integral gain: the multiplier's step per unit of the budget's excess (the plain Lagrangian's rate)."""
    kp: NonNegReal = 0.0
    """Proportional gain (0: none)."""
    kd: NonNegReal = 0.0
    """Derivative gain on rises of the excess (0: none)."""
    window: PosInt = 20
    """The last this-many finished episodes (of every environment) enter each update."""
    error: Literal["absolute", "relative"] = neutral("absolute")
    """What the gains multiply: ``absolute``, the window's damage per km minus the budget; ``relative``, that
    excess over the budget, bounded to [-1, 1] (the gains then do not depend on the budget's scale, and the
    integral unwinds as fast as it winds up; round ``lagrange2``)."""

    @model_validator(mode="after")
    def _relative_needs_a_budget(self) -> "LagrangianConfig":
        if self.error == "relative" and self.budget <= 0:
            raise ValueError(f"error='relative' divides by the budget: give budget > 0 (got {self.budget})")
        return self


class DemonstrationData(Section):
    """The expert's demonstrations an agent learns from (``algo.demonstrations.data``; ``uarl.rl.demos``): the
    IDM/MOBIL expert on the training maps, seen through the run's own observation (encoder, history, previous
    action), a ``dart_fraction`` of its episodes with the executed action perturbed (DART: AR(1) noise of
    stationary sd ``dart_sd``, step correlation ``dart_rho``), the expert's own command the cloning label."""

    transitions: PosInt = 20_000
    """At least this many transitions, in whole episodes (the first episodes to finish, in a fixed order)."""
    dart_fraction: Annotated[Real, Field(ge=0, le=1)] = 0.5
    """The share of episodes driven with DART noise on the executed action (the rest: the expert's command)."""
    dart_sd: NonNegReal = 0.3
    dart_rho: Annotated[Real, Field(ge=0, lt=1)] = 0.8
    seed: NonNegInt = 0
    """The demonstrations' own seed: every episode's env seed and noise come from it (``uarl.rl.demos.demo_seed``;
    disjoint from the evaluation episodes' and from every run's)."""


class DemonstrationsConfig(Section):
    """An agent that learns from the expert's demonstrations (``algo.demonstrations``; ddpg; ``uarl.rl.ddpg``):
    DDPGfD (Vecerik et al. 2017), the Q-filter (Nair et al. 2018), TD3+BC's scaled actor loss (Fujimoto and Gu
    2021), RLPD's symmetric sampling (Ball et al. 2023). With it the agent acts with its (cloned) actor from the
    first step, not at random before ``learning_starts``."""

    data: DemonstrationData = DemonstrationData()
    clone_epochs: NonNegInt = 0
    """Epochs of behaviour cloning of the actor on the labels (the expert's commands) before any RL step; the
    target actor is copied. 0: the actor starts untrained."""
    clone_lr: PosReal = 1e-3
    clone_batch: PosInt = 256
    critic_warmup: NonNegInt = 0
    """Gradient steps of the critic alone on the demonstrations before any RL step (TD targets of the target
    actor: the value of the cloned actor)."""
    share: Annotated[Real, Field(ge=0, lt=1)] = 0.0
    """The fraction of every batch drawn from the demonstrations (never evicted; 0: none)."""
    bc_weight: NonNegReal = 0.0
    """lambda of the actor loss ``-lambda Q / mean|Q| + |pi(s) - a_expert|^2`` (the cloning error on the batch's
    demonstrations; TD3+BC's alpha 2.5). 0: DDPG's actor loss ``-Q`` (no cloning term)."""
    q_filter: bool = False
    """The cloning error only where the critic prefers the expert's command: Q(s, a_expert) > Q(s, pi(s))."""

    @model_validator(mode="after")
    def _consistent(self) -> "DemonstrationsConfig":
        if self.bc_weight > 0 and self.share == 0:
            raise ValueError(f"bc_weight={self.bc_weight}: the cloning term needs demonstrations in the batch "
                             "(give share > 0)")
        if self.q_filter and self.bc_weight == 0:
            raise ValueError("q_filter=true masks the cloning term: give bc_weight > 0")
        if not (self.clone_epochs or self.critic_warmup or self.share):
            raise ValueError("demonstrations: give at least one of clone_epochs, critic_warmup, share > 0")
        return self


class AlgoConfig(Section):
    """The RL algorithm and its hyperparameters (05_train); every condition of a study shares them.

    ``name``: ``ddpg`` (the paper's: stable-baselines3's DDPG with the stabilisers of
    ``uarl.rl.ddpg``), ``td3`` or ``sac`` (stable-baselines3's), built through one registry
    (``uarl.rl.algos``). In a run's identity this section keeps its first name, ``ddpg``, and an
    option enters only where the algorithm has it (``uarl.algorithms``: each algorithm declares its options)."""

    name: AlgoName = neutral("ddpg")
    gamma: Annotated[Real, Field(gt=0, le=1)] = 0.98
    tau: Annotated[Real, Field(gt=0, le=1)] = 0.005
    learning_rate: PosReal = 1e-4
    buffer_size: PosInt = 20_000
    learning_starts: NonNegInt = 3_000
    batch_size: PosInt = 128
    gradient_steps: PosInt = 1
    """Gradient steps after each step of the parallel environments."""
    action_noise: NonNegReal = 0.15
    """Standard deviation of the Gaussian exploration noise (ddpg, td3; sac explores by its own policy)."""
    noise_correlation: Annotated[Real, Field(ge=0, lt=1)] = neutral(0.0)
    """The exploration noise's correlation from one step to the next (ddpg, td3): an AR(1) process
    ``n_t = rho n_(t-1) + sqrt(1 - rho^2) e_t`` with the stationary sd ``action_noise``, so that at 0.9 a push
    lasts about 10 steps (2 s): a sustained steer, as a lane change around a parked car needs, where white
    noise (0, the default and every earlier run's) averages out within a step or two. Each environment's
    process runs on across its episodes (``uarl.rl.crn.CorrelatedNoise``, ``StreamNoise``)."""
    actor_warmup: NonNegInt = 0
    """Gradient steps at the start that update only the critic (``uarl.rl.ddpg``; ddpg only), so that the
    actor does not start on an untrained critic. 0 by default: at 1000 it neither removed the dip
    in distance after ``learning_starts`` nor learned as well (docs/study-v1.md, "Learning robustness")."""
    preact_l2: NonNegReal = 0.0
    """Weight of mean(pre-tanh actor output^2) in the actor loss (0: none; ddpg only)."""
    policy_delay: PosInt = 2
    """td3: critic updates per actor (and target) update."""
    target_policy_noise: NonNegReal = 0.2
    """td3: standard deviation of the smoothing noise on the target action."""
    target_noise_clip: NonNegReal = 0.5
    """td3: clip of that noise."""
    ent_coef: Literal["auto"] | PosReal = "auto"
    """sac: the entropy coefficient ("auto": learned, stable-baselines3's default)."""
    encoder: EncoderName = encoders.DEFAULT
    """How actor and critic see the camera. ``il_features``: the frozen IL network's pooled
    features (computed once per step; MLPs on features + speed; ``uarl.rl.encoder``).
    ``cnn``: the reference, an SB3 CNN on the image trained end to end by the RL losses.
    ``perception``: the perception network's affordances read from the frame (``uarl.perception``;
    MLPs on them + speed). ``privileged``: the same affordances read from the simulator: the upper
    bound of what perception can give, a reference that no study condition may use."""
    net_arch: tuple[PosInt, ...] = (64, 64)
    cnn_features: PosInt = 64
    """Output size of the CNN (``encoder: cnn`` only)."""
    share_features_extractor: bool = False
    """One CNN for actor and critic (``encoder: cnn``; in SB3 2.9 trained by the actor loss only)."""
    demonstrations: DemonstrationsConfig | None = neutral(None)
    """Learning from the expert's demonstrations (``DemonstrationsConfig``; ddpg); None: none (every record before it)."""
    lagrangian: LagrangianConfig | None = neutral(None)
    """A collision-cost budget enforced by an adaptive multiplier (``LagrangianConfig``); None: the paper's fixed
    reward. Any algorithm of the registry (a reward wrapper, ``uarl.rl.lagrangian``)."""
    history: PosInt = neutral(1)
    """``encoder: perception`` / ``privileged``: the observation holds the last ``history`` affordance vectors
    (oldest first; at an episode's start the first one repeated), so that the agent sees how they change from
    step to step: closing speeds, which one frame does not show. 1: the current one only."""
    previous_action: bool = neutral(False)
    """The agent also observes its own previous action (``prev_action``; zeros at an episode's
    start): what it did, not a privileged simulator quantity."""
    encoder_compile: bool = neutral(True, old=False)
    """``encoder: il_features``: the frozen IL encoder compiled by ``torch.compile`` (inductor, weights
    frozen; a C++ compiler at run time, ~1 min per process and batch size). Measured (Intel Xeon, one
    thread): ~2x per call; its features differ from eager's in the 7th digit, so another run (another
    identity). The default since the fast path (``make bench``); ``false``: eager, and no compiler needed
    (every profile up to the second edition pins it: ``EDITION2_NUMERICS``)."""
    encoder_dtype: Literal["auto", "float32", "bfloat16"] = neutral("auto", old="float32")
    """``encoder: il_features``: the frozen IL encoder's precision. ``bfloat16``: BatchNorm folded, bf16
    convolutions in channels-last (AMX / AVX512-bf16 CPUs, CUDA); measured (Intel Xeon, one thread,
    batch 2) ~1.9x per call, features within ~0.5% of float32's: another run. ``float32``: the
    full-precision path (every profile up to the second edition pins it). The default since the fast path,
    ``auto``: bfloat16 where this machine has bf16 units, else float32 (on an AMD EPYC with AVX2 only, bf16
    ran 6x slower), resolved when the parameters are validated (``uarl.precision.resolve_dtype``), so a
    run's identity names the precision it computes in."""

    @model_validator(mode="after")
    def _applies(self) -> "AlgoConfig":
        enc, only = encoders.get(self.encoder), encoders.options_of_one()
        if self.encoder_dtype == "auto":  # this machine's precision (encoders without the option: the old value)
            object.__setattr__(self, "encoder_dtype", resolve_dtype("auto") if "encoder_dtype" in enc.options else _old_value(
                type(self).model_fields["encoder_dtype"]))
        for f, algos in algorithms.options_of_some().items():
            if f in self.model_fields_set and self.name not in algos and getattr(self, f) != type(self).model_fields[f].default:
                raise ValueError(f"{f}={getattr(self, f)!r} is an option of {' and '.join(algos)} only "
                                 f"(name={self.name!r}); allowed algorithms: {', '.join(algorithms.ALGORITHMS)}")
        if self.demonstrations is not None and enc.image_policy:
            raise ValueError(f"demonstrations: an option of the encoders "
                             f"{', '.join(n for n, e in encoders.ENCODERS.items() if not e.image_policy)} "
                             f"(encoder={self.encoder!r} would store every frame)")
        if self.history != 1 and not enc.affordances:
            raise ValueError(f"history={self.history!r} is an option of the encoders {' and '.join(encoders.with_affordances())} "
                             f"only (encoder={self.encoder!r})")
        for f, owner in only.items():  # unset, or set to the value a profile pins (the old default): not applicable
            if owner != self.encoder and f in self.model_fields_set and getattr(self, f) != _old_value(type(self).model_fields[f]):
                raise ValueError(f"{f}={getattr(self, f)!r} is an option of encoder {owner!r} only "
                                 f"(encoder={self.encoder!r}); allowed encoders: {', '.join(encoders.ENCODERS)}")
        return self

    def __identity__(self) -> dict:
        return fields_identity(self, exclude={f for f, a in algorithms.options_of_some().items() if self.name not in a}
                               | {f for f, owner in encoders.options_of_one().items() if owner != self.encoder})


def _old_value(field):
    """An option's value from before it existed (``neutral``'s ``old``), else its default."""
    declared, old = neutral_old(field)
    return old if declared else field.default


class RunConfig(Section):
    """The RL runs (05_train): seeds, length, checkpoints, environments, evaluation."""

    total_steps: PosInt = 15_000
    """Environment transitions, all parallel environments together."""
    n_envs: PosInt = 2
    """Parallel environments; a multiple of the number of training maps (every map driven)."""
    duration: PosReal = SCENARIO["duration"]
    seeds: tuple[NonNegInt, ...] = (0,)
    checkpoint_every: PosInt = 2_000
    record_every: PosInt = 25
    max_recorded: NonNegInt = 40
    random_episodes_per_map: PosInt = 5
    """Episodes of a random policy per training map: the 'learned to drive' yardstick."""
    workers: NonNegInt = 0
    """Runs in parallel (0: one per core; local backend)."""
    device: Device = "auto"
    """Where the DDPG updates and the risk forward run ("auto": CUDA when present)."""
    backend: Literal["local", "ray"] = "local"
    """How the runs are fanned out: a local process pool, or one Ray task per run."""
    ray_address: str | None = None
    """Ray cluster to join (e.g. "10.0.0.1:6379" after ``ray start --head``); None: a local Ray instance."""
    risk_every: PosInt = 2
    """The risk estimator runs on an environment's state every k-th step of its episode (first
    and last step always) and holds its value in between (k times fewer risk forwards)."""
    risk_schedule: Literal["episode", "aligned"] = neutral("aligned", old="episode")
    """``episode``: every k-th step of each episode (the first study's and the second edition's, pinned
    in their profiles); ``aligned`` (the default since the fast path): every k-th step of the vector env, all
    environments in one batched forward (first and last steps still always; ``uarl.rl.reward.RiskAwareVecReward``)."""
    common_random_numbers: bool = neutral(False)
    """Paired runs (one seed, different conditions) draw the same random numbers for the same things
    (``uarl.rl.crn``): the k-th episode of environment i has the same seed, the t-th action the same
    exploration noise, and an estimator's dropout masks a torch stream of their own; without it
    (the first study's runs, the tuning's) the streams part as soon as two runs' episodes end apart."""
    diagnostics_every: PosInt = 500
    """Steps between two rows of ``diagnostics.csv`` (critic Q, actor pre-tanh, actions)."""
    one_kind_per_seed: bool = neutral(False)
    """Every arm of a seed trains on one machine kind (``uarl.artifacts.machine_kind``: the CPU kernels a run's
    floats depend on): a runner on another kind than a seed's recorded arms leaves that seed's runs to a machine
    of their kind (``uarl.records.plan``), so paired runs never differ by their machine."""
    eval_episodes_per_map: NonNegInt = neutral(0)
    """After training, the final policy drives this many fixed evaluation episodes (``uarl.rl.competence``:
    deterministic, the same env seeds for every run and policy) on every training map and the held-out
    map, into ``evaluation.csv`` (0: none, the first study's runs)."""

    @model_validator(mode="after")
    def _seeds(self) -> "RunConfig":
        if not self.seeds:
            raise ValueError("seeds: give at least one seed")
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds={list(self.seeds)}: each seed once")
        return self


class RiskStudyConfig(Section):
    """The risk-signal validity study (04_risk_signals)."""

    policies: tuple[Literal["random", "perturbed_expert"], ...] = ("random", "perturbed_expert")
    episodes_per_map: PosInt = 10
    """Episodes of every policy on every map (training maps and the held-out map)."""
    policy_episodes_per_map: PosInt = 3
    """Episodes of every trained DDPG run (with its training noise) on every map (06_policy_signals)."""
    policy_conditions: tuple[Name, ...] | None = None
    """Conditions whose runs 06_policy_signals drives (None: every condition)."""
    policy_seeds: tuple[NonNegInt, ...] | None = None
    """Seeds of those runs that 06_policy_signals drives (None: every seed)."""
    duration: PosReal = SCENARIO["duration"]
    horizons: tuple[PosInt, ...] = (5, 10, 25)
    """k: 'collision (or leaving the road) within the next k steps'."""
    signals: tuple[RiskSpec, ...] = (
        RiskSpec(estimator="mc_dropout"), RiskSpec(estimator="mc_dropout_last"),
        RiskSpec(estimator="ensemble"), RiskSpec(estimator="untrained"),
    )
    """The image-based estimators evaluated (speed, gap, time to collision and lateral offset always are)."""
    n_boot: PosInt = 1000
    """Episode-cluster bootstrap replicates of every AUROC."""
    cv_folds: Annotated[Int, Field(ge=2)] = 5
    cost_calls: PosInt = 30
    """Timed calls (2 states each, as in a 2-env RL step) per estimator."""
    signal_draws: PosInt = neutral(1)
    """Independent draws of every stochastic signal (MC dropout's masks; ``Estimator.stochastic``) on the same
    states: 04 reports each one's AUROC spread between draws (the noise floor of a comparison of two MC
    estimators) and each one's draw-averaged AUROC difference from the first stochastic signal listed, with an
    interval over episodes and draws. 1: the single draw of every other table only."""

    @model_validator(mode="after")
    def _one_signal_per_estimator(self) -> "RiskStudyConfig":
        names = [s.estimator for s in self.signals]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise ValueError(f"signals: estimator(s) {twice} listed twice; the tables name each signal by its estimator: "
                             "list each estimator once")
        return self


class PreregConfig(Section):
    """The pre-registration of a study (``uarl.analysis.prereg``: ``figures/prereg.md``, generated from these
    parameters and committed before the study's first run)."""

    required: bool = False
    """05 trains no run of this study unless its pre-registration is committed and matches the parameters."""
    equivalence_margin: Annotated[Real, Field(gt=0, lt=1)] = 0.0764
    """TOST margin of the primary comparison: relative changes within ±this count as no difference
    (the paper's effect, -7.64%)."""
    superiority_effect: Annotated[Real, Field(gt=-1, lt=0)] = -0.0764
    """The effect the seeds are powered to detect (the paper's)."""
    alpha: Annotated[Real, Field(gt=0, lt=0.5)] = 0.05
    power: Annotated[Real, Field(gt=0.5, lt=1)] = 0.8
    pilot_sd_log_ratio: PosReal | None = None
    """The pilot's paired spread (sd over seeds of log(treatment/control) of the primary metric): the seeds follow from it."""
    secondary: tuple[tuple[Name, Name], ...] = ()
    """(treatment, control) pairs tested as the secondary family (Holm)."""
    competence_gate: Annotated[Real, Field(ge=0, le=1)] = 0.8
    """A run whose final policy's limit rate on the training maps is below this is reported as failing
    the competence gate (never dropped)."""
    notes: tuple[str, ...] = ()
    """Where the doses and the spread came from, and anything else the analysis must state."""
    ms_per_transition: PosReal | None = None
    """Measured CPU cost of one transition of the agent without an IL-network estimator (the tuning's
    runs): with the next two, the protocol states the plan's wall time."""
    ms_per_transition_il: PosReal | None = None
    """The same for a condition whose estimator runs the IL network (mc_dropout, ensemble, untrained)."""
    parallel_runs: PosInt = 2
    """Runs at a time on the machine the wall time is stated for (2 cores: 2)."""


class CompetenceConfig(Section):
    """How well every policy drives (08_competence, ``uarl.rl.competence``)."""

    episodes_per_map: PosInt = 10
    """Fixed evaluation episodes per map (training maps and the held-out map) of the reference
    policies (expert, IL, random); trained policies are evaluated on the first
    ``run.eval_episodes_per_map`` of the same episodes; every evaluation episode has the
    training episodes' limits (``run.duration``, the scenario's distance)."""


class GateConfig(Section):
    """The deployment gate on the study's final policies (08_competence, ``uarl.procedures.gate``): no training."""

    shares: tuple[Annotated[Real, Field(gt=0, lt=1)], ...] = (0.05, 0.1, 0.2)
    """Each gate fires on these shares of the ungated policy's states (its thresholds set on them)."""
    episodes_per_map: PosInt | None = None
    """The fixed evaluation episodes per map of each drive (None: ``run.eval_episodes_per_map``)."""
    max_policies: PosInt | None = None
    """At most this many final policies (the finished runs in their order; None: every one that can be rebuilt)."""

    @model_validator(mode="after")
    def _shares(self) -> "GateConfig":
        if not self.shares:
            raise ValueError("gate.shares: give at least one share in (0, 1)")
        return self


class ResultsConfig(Section):
    compare_to: Name = "baseline"
    """The condition every other one is compared with."""
    n_boot: PosInt = 10_000
    primary_treatment: Name | None = None
    """The primary comparison, fixed before the runs: this condition's mean collision speed
    (all of training) against each of ``primary_controls`` (None: no primary comparison)."""
    primary_controls: tuple[Name, ...] = ()
    speed_bins: tuple[NonNegReal, ...] = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 15.0, 25.0)
    """Edges (m/s) of the speed bins of the matched comparisons and of Fig. 4."""
    flat_window: Annotated[Real, Field(gt=0, lt=1)] = 0.2
    """The last fraction of training over which the baseline's distance per episode must be flat."""
    flat_tolerance: Annotated[Real, Field(gt=0)] = 0.15
    """'Flat': the fitted change of distance per episode across that window is within this
    fraction of its mean (mean over the baseline's seeds)."""
    protocol: Literal["exploratory", "registered"] = "registered"
    """Which analyses 07 writes and which claims ledger it keeps. ``exploratory``: the first study's (profile v1,
    no pre-registration: its figures byte for byte). ``registered``: those and the pre-registered ones that the
    profile's ``prereg`` section fixes (``uarl.analysis.protocol``, registered: superiority and TOST, the fitted dose-response,
    the positive control, deployment, the mechanism), on the runs finished so far while the study is in
    progress (every verdict then names the seeds it has), marked not final unless the parameters render to the
    committed protocol."""
    mechanism_k: tuple[PosInt, ...] = (10, 25)
    """The mechanism analysis: g's AUROC for a collision within this many steps."""


class Study(Section):
    publish: bool = False
    """The profile publishes: figures to ``figures/``, run records to ``results/<profile>/``, and only
    from a committed work tree (``uarl.paths``). A property of the profile, not an override."""
    figures_dir: Annotated[str, Field(pattern=r"^[A-Za-z0-9_./-]+$")] = "figures"
    """Where a publishing profile's figures and tables go, relative to the repository (the first
    study's: ``results/v1/figures``). A property of the profile, not an override."""
    seed: NonNegInt = 0
    """Seeds everything: data, splits, networks, runs (with each run's own seed)."""
    env: EnvConfig = EnvConfig()
    data: DataConfig = DataConfig()
    il: ILConfig = ILConfig()
    perception: PerceptionConfig = PerceptionConfig()
    table1: Table1Config = Table1Config()
    calibration: CalibrationConfig = CalibrationConfig()
    risk_study: RiskStudyConfig = RiskStudyConfig()
    reward: RewardConfig = RewardConfig()
    algo: AlgoConfig = AlgoConfig()
    run: RunConfig = RunConfig()
    competence: CompetenceConfig = CompetenceConfig()
    gate: GateConfig = GateConfig()
    prereg: PreregConfig = PreregConfig()
    conditions: tuple[Condition, ...] = (
        Condition(name="baseline"),
        Condition(name="uncertainty_aware", l_risk=0.02, risk=RiskSpec(estimator="mc_dropout_fast", params={"compile": True})),
    )
    """Without a ``conditions`` list: the baseline and the aware agent at the default numerics (MC dropout
    p 0.3, N 20 in ``FastMC``'s operations, bf16, compiled). Every committed profile lists its own."""
    results: ResultsConfig = ResultsConfig()

    @model_validator(mode="after")
    def _cross(self) -> "Study":
        names = [c.name for c in self.conditions]
        if not names:
            raise ValueError("conditions: give at least one condition")
        if len(set(names)) != len(names):
            raise ValueError(f"conditions: names must be unique, got {names}")
        if self.results.compare_to not in names:
            raise ValueError(f"results.compare_to={self.results.compare_to!r}: not a condition; allowed: {names}")
        for field_name, value in (("results.primary_treatment", (self.results.primary_treatment,) if self.results.primary_treatment else ()),
                                  ("results.primary_controls", self.results.primary_controls),
                                  ("risk_study.policy_conditions", self.risk_study.policy_conditions or ())):
            unknown = [v for v in value if v not in names]
            if unknown:
                raise ValueError(f"{field_name}={list(value)}: {unknown} not a condition; allowed: {names}")
        if self.results.primary_controls and not self.results.primary_treatment:
            raise ValueError("results.primary_controls needs results.primary_treatment")
        extra_seeds = [s for s in (self.risk_study.policy_seeds or ()) if s not in self.run.seeds]
        if extra_seeds:
            raise ValueError(f"risk_study.policy_seeds={list(self.risk_study.policy_seeds)}: {extra_seeds} not in run.seeds={list(self.run.seeds)}")
        edges = self.results.speed_bins
        if len(edges) < 2 or any(b <= a for a, b in zip(edges, edges[1:])):
            raise ValueError(f"results.speed_bins={list(edges)}: give at least two increasing edges")
        if self.run.n_envs % len(self.env.train_maps):
            raise ValueError(f"run.n_envs={self.run.n_envs}: must be a multiple of the {len(self.env.train_maps)} "
                             f"training maps {list(self.env.train_maps)} so that every map is driven equally")
        return self

    def seeds_of(self, condition: Condition) -> tuple[int, ...]:
        """The seeds of one condition (its own, else ``run.seeds``)."""
        return tuple(condition.seeds) if condition.seeds is not None else tuple(self.run.seeds)

    def condition(self, name: str) -> Condition:
        for c in self.conditions:
            if c.name == name:
                return c
        raise ConfigError(f"condition={name!r}: allowed {[c.name for c in self.conditions]}")


# --------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------
def _clean_loc(loc) -> str:
    """A parameter's dotted name from pydantic's error location, without the tags it gives the members of a union
    (``literal['auto']``, ``function-after[...]``: internal text, never a parameter name)."""
    return ".".join(str(x) for x in loc if isinstance(x, int) or re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", str(x)))


def _message(err: dict) -> str:
    if err["type"] == "extra_forbidden":
        return "unknown parameter"
    return re.sub(r"^Value error, ", "", err["msg"])


def _describe_all(errors: list[dict]) -> list[str]:
    """One line per parameter: a union's alternatives joined by "or" (``'auto'`` or a number), no internals."""
    grouped: dict[str, tuple] = {}
    for err in errors:
        loc = _clean_loc(err["loc"])
        value, msgs = grouped.setdefault(loc, (err.get("input"), []))
        if _message(err) not in msgs:
            msgs.append(_message(err))
    return [f"{loc}={value!r}: {' or '.join(msgs)}" if loc else " or ".join(msgs) for loc, (value, msgs) in grouped.items()]


def _describe(err: dict) -> str:
    return _describe_all([err])[0]


def _allowed(model: type[BaseModel]) -> list[str]:
    return sorted(model.model_fields)


def _model_of(annotation) -> type[BaseModel] | None:
    """The section model an annotation holds: itself, or the model of an optional one (``LagrangianConfig | None``)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    models = [a for a in typing.get_args(annotation) if isinstance(a, type) and issubclass(a, BaseModel)]
    return models[0] if len(models) == 1 else None


def _section_model(path: list[str]) -> type[BaseModel] | None:
    model: Any = Study
    for part in path:
        field = model.model_fields.get(part) if model is not None else None
        if field is None:
            return None
        model = _model_of(field.annotation)
    return model


def _merge(into: dict, value: dict) -> dict:
    """``value`` merged onto ``into``, section by section (a section given whole keeps what it does not name)."""
    out = dict(into)
    for k, v in value.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def set_dotted(spec: dict, name: str, value: Any, source: str) -> None:
    """``spec[a][b] = value`` for ``name = "a.b"``; the name must be a declared parameter."""
    if name in ("profile", "publish", "figures_dir"):
        raise ConfigError(f"{source}: {name!r} cannot be overridden; choose the profile with --profile")
    off = value is not True if name == "prereg.required" else (
        name == "prereg" and isinstance(value, dict) and "required" in value and value["required"] is not True)
    if off:  # the protocol check is a property of the profile: an override may ask for it, never switch it off
        raise ConfigError(f"{source}: {name!r}: the protocol check cannot be switched off by an override "
                          "(a profile's prereg.required is set in its params file); allowed: true")
    if name.split(".")[0] == "prereg" and isinstance(spec.get("prereg"), dict) and spec["prereg"].get("required") is True:
        raise ConfigError(f"{source}: {name!r}: a registered profile's protocol (prereg) is its committed "
                          "pre-registration and cannot be overridden; allowed: no prereg override")
    parts = name.split(".")
    model: Any = Study
    for i, part in enumerate(parts):
        if model is None:
            raise ConfigError(f"{source}: {name!r}: {'.'.join(parts[:i])} has no sub-parameters")
        if part not in model.model_fields:
            where = ".".join(parts[:i]) or "the study"
            raise ConfigError(f"{source}: {name!r} is not a parameter; parameters of {where}: {_allowed(model)}")
        model = _model_of(model.model_fields[part].annotation)
    node = spec
    for part in parts[:-1]:
        if node.get(part) is None:
            node[part] = {}
        node = node[part]
        if not isinstance(node, dict):
            raise ConfigError(f"{source}: {name!r}: {part} is not a section")
    old = node.get(parts[-1])
    # a section given whole merges onto the profile's: what it does not name keeps the profile's (or the earlier -p's) value
    node[parts[-1]] = _merge(old, value) if isinstance(value, dict) and isinstance(old, dict) else value


class _UniqueKeyLoader(yaml.SafeLoader):
    """YAML that refuses a key given twice in one mapping (PyYAML would keep the last silently)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


# YAML 1.2 floats: PyYAML (YAML 1.1) reads 1e-4 as the string "1e-4"
_UniqueKeyLoader.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(r"""^(?:
    [-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X), list("-+0123456789."))


def load(profile: str, overrides: dict[str, Any] | None = None) -> Study:
    """The study of ``params/<profile>.yaml`` with dotted-name overrides, validated."""
    path = PARAMS / f"{profile}.yaml"
    if not path.exists():
        known = sorted(p.stem for p in PARAMS.glob("*.yaml"))
        raise ConfigError(f"profile={profile!r}: no {path}; known profiles: {known}")
    try:
        spec = yaml.load(path.read_text(), Loader=_UniqueKeyLoader)
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML ({e})") from None
    spec = {} if spec is None else spec
    if not isinstance(spec, dict):
        raise ConfigError(f"{path}: must be a mapping of sections {_allowed(Study)}, got {type(spec).__name__}")
    for name, value in (overrides or {}).items():
        set_dotted(spec, name, value, f"override of {path.name}")
    return validate(spec, str(path))


LEGACY_SECTIONS = {"ddpg": "algo"}
"""Old section name -> new: manifests written before the rename stay readable."""
LEGACY_OPTIONS = {("results", "edition"): ("protocol", {1: "exploratory", 2: "registered"})}
"""(section, old option) -> (new option, old value -> new value): a manifest written before the rename reads as it
meant; new parameters that use the old name are refused, naming the new one."""


def _legacy_options(spec: dict, source: str, recorded: bool) -> dict:
    for (section, old), (new, values) in LEGACY_OPTIONS.items():
        sec = spec.get(section)
        if not isinstance(sec, dict) or old not in sec:
            continue
        if not recorded:
            raise ConfigError(f"{source}: {section}.{old} is now {section}.{new} "
                              f"({', '.join(f'{k} -> {v}' for k, v in values.items())}); allowed: {sorted(values.values())}")
        if sec[old] not in values:
            raise ConfigError(f"{source}: {section}.{old}={sec[old]!r}: allowed {sorted(values)}")
        sec = {k: v for k, v in sec.items() if k != old}
        sec.setdefault(new, values[spec[section][old]])
        spec = {**spec, section: sec}
    return spec


def _changed_defaults() -> dict[str, dict[str, Any]]:
    """Section -> {option: old value} for every option whose default moved away from the value that reproduces the
    behaviour from before (``neutral(new, old=...)``): what a record written before the move means by leaving it out."""
    out: dict[str, dict[str, Any]] = {}
    for section, f in Study.model_fields.items():
        model = f.annotation
        if not (isinstance(model, type) and issubclass(model, Section)):
            continue
        for name, g in model.model_fields.items():
            declared, old = neutral_old(g)
            if declared and canonical(g.default) != old:
                out.setdefault(section, {})[name] = old
    return out


def validate(spec: dict, source: str = "<parameters>", recorded: bool = False) -> Study:
    """A study from a mapping of sections. ``recorded``: the mapping is a record's (a manifest's parameters or a
    run's identity), written when an option left out meant its old value: an option whose default has changed
    since (``_changed_defaults``) takes its old value where the record leaves it out."""
    if isinstance(spec, dict) and recorded:
        spec = dict(spec)
        for section, olds in _changed_defaults().items():
            names = [section, *[k for k, v in LEGACY_SECTIONS.items() if v == section]]
            key = next((n for n in names if n in spec), section)
            if spec.get(key) is None or isinstance(spec.get(key), dict):
                spec[key] = {**olds, **(spec.get(key) or {})}
    if isinstance(spec, dict):
        for old, new in LEGACY_SECTIONS.items():
            if old in spec:
                if new in spec:
                    raise ConfigError(f"{source}: give {new!r} only ({old!r} is its old name), not both")
                spec = {(new if k == old else k): v for k, v in spec.items()}
        spec = _legacy_options(spec, source, recorded)
    try:
        return Study(**spec)
    except ValidationError as e:
        lines = _describe_all(e.errors())
        hint = ""
        for err in e.errors():
            if err["type"] == "extra_forbidden":
                parent = _section_model([str(x) for x in err["loc"][:-1]])
                if parent is not None:
                    hint = f" (parameters of {'.'.join(map(str, err['loc'][:-1])) or 'the study'}: {_allowed(parent)})"
                    break
        raise ConfigError(f"{source}: " + "; ".join(lines) + hint) from None
    except TypeError as e:  # a section that is not a mapping
        raise ConfigError(f"{source}: {e}") from None


def parse_override(value: str) -> Any:
    """A ``-p`` value: YAML (lists, numbers, booleans), then typed by its declared field."""
    try:
        return yaml.load(value, Loader=_UniqueKeyLoader)
    except yaml.YAMLError:
        return value


def describe(study: Study, *sections: str) -> dict:
    """The named sections as plain data (for printing in a notebook)."""
    dump = study.model_dump(mode="json")
    return {s: dump[s] for s in sections} if sections else dump

