"""Declared behaviour versions: what an artifact's identity knows of the code that made it.

An artifact's key (``uarl.artifacts.Artifact.key``) hashes its effective parameters, the
identities of the artifacts it reads and, for each *component* that can change what it
contains, the version declared here. It does not hash source files: a docstring, a
comment, a refactor, a log reader, analysis code or a code path the artifact does not
take never changes a key, so committed run records outlive every such change.

**Bump a component's version (by one) whenever you change what it computes** -- a
formula, a default inside the code, an RNG draw, the order of floating-point operations,
a column it logs. The replay test (``tests/test_replay.py``: golden runs under
``tests/golden/`` re-trained and compared column by column, exactly) catches a behaviour
change that was not declared and names the components to look at; after a bump, refresh
the golden runs (``python -m uarl.golden write``). A bump without a behaviour change only
costs a re-run of what depends on it.

What each component covers:
"""

from __future__ import annotations

from pydantic import BaseModel, Field

from uarl import encoders
from uarl.artifacts import canonical

COMPONENTS: dict[str, tuple[int, str]] = {
    # component: (version, what it covers)
    "scenario": (1, "uarl/scenario/sim.py: maps, traffic, parked cars, vehicle physics, camera, waypoints, termination, info"),
    "expert": (1, "uarl/scenario/expert.py: the IDM/MOBIL expert's steering and speed"),
    "demonstrations": (1, "uarl/scenario/data.py and notebooks/01_data make(): collection schedule, balancing, dataset files"),
    "il_network": (1, "uarl/imitation/model.py: the ResNet18-with-dropout architecture and its initialisation"),
    "il_training": (1, "uarl/imitation/train.py and notebooks/02_imitation make(): split, augmentation, Huber loss, "
                       "optimiser, early stopping, member files"),
    "mc_dropout": (1, "uarl/imitation/uncertainty.py: MC-dropout passes, mean and unbiased variance, NLL/MSE/L1"),
    "table1": (1, "notebooks/03_mc_dropout make(): the Table I rows, Fig. 3's predictions, the variance findings"),
    "calibration": (1, "uarl/risk/estimators.py calibrate() and notebooks/03_mc_dropout make_calibration(): the states drawn, "
                       "the placebos' reference g and bank"),
    "reward": (1, "uarl/rl/reward.py: R = l_task R_task - l_coll v^2 1[coll] - l_risk v^2 g, the risk schedule (risk_every)"),
    "estimator.mc_dropout": (1, "uarl/risk/estimators.py MCDropout"),
    "estimator.mc_dropout_fast": (2, "uarl/risk/estimators.py MCDropoutFast and uarl/imitation/uncertainty.py FastMC (folding, "
                                     "the shared prefix, numpy masks seeded from torch's stream, dtype); 2: 16-bit masks"),
    "estimator.mc_dropout_last": (1, "uarl/risk/estimators.py MCDropoutLast"),
    "estimator.ensemble": (1, "uarl/risk/estimators.py Ensemble"),
    "estimator.constant": (1, "uarl/risk/estimators.py Constant"),
    "estimator.shuffled": (1, "uarl/risk/estimators.py Shuffled"),
    "estimator.untrained": (1, "uarl/risk/estimators.py Untrained (and untrained_network)"),
    "estimator.oracle": (1, "uarl/risk/estimators.py Oracle"),
    "estimator.mahalanobis": (1, "uarl/risk/estimators.py Mahalanobis and fit_feature_gaussian (the training states drawn, "
                                 "the Ledoit-Wolf fit, d2 -> g)"),
    "affordances": (1, "uarl/scenario/affordances.py: the road and object quantities the simulator labels (names, scales, clips)"),
    "affordances.lane": (1, "uarl/scenario/affordances.py raw_lane / route / along_lane: the lane-frame set (objects "
                            "along the ego's lane, their offset from it, the in-lane gap)"),
    "affordances.lane_view": (1, "uarl/scenario/affordances.py raw_lane_view: the lane-frame set within the camera's view"),
    "perception": (1, "uarl/perception/: the noise-injected expert rollouts, the CNN, its training, split and metrics"),
    "encoder.perception": (1, "uarl/rl/encoder.py PerceptionObservation: the perception network's predictions + speed"),
    "encoder.privileged": (1, "uarl/rl/encoder.py AffordanceObservation: the simulator's affordances + speed (reference)"),
    "encoder.il_features": (1, "uarl/rl/encoder.py: frozen IL features and the MLP policy on them"),
    "encoder.cnn": (1, "stable-baselines3's CombinedExtractor CNN, as configured in uarl/rl/train.py"),
    "algo.ddpg": (1, "uarl/rl/ddpg.py and its construction in uarl/rl/algos.py: SB3 DDPG, actor warm-up, pre-tanh penalty, noise"),
    "algo.td3": (1, "uarl/rl/algos.py: stable-baselines3's TD3 as constructed there (noise, policy delay, target smoothing)"),
    "algo.demonstrations": (1, "uarl/rl/ddpg.py's demonstration options (cloning, critic warm-up, the batch's share, "
                               "the scaled actor loss with its cloning term and Q-filter, acting with the clone from "
                               "the first step) and their use in uarl/rl/train.py"),
    "demonstrations.rl": (1, "uarl/rl/demos.py: the expert's demonstrations through the run's observation (episode "
                             "seeds, DART, Minari episodes, the reward's parts)"),
    "algo.lagrangian": (1, "uarl/rl/lagrangian.py: the collision-cost multiplier, its PID update and the shaped reward"),
    "algo.sac": (1, "uarl/rl/algos.py: stable-baselines3's SAC as constructed there (entropy coefficient, policy)"),
    "observation.history": (1, "uarl/rl/encoder.py AffordanceHistory: the last k affordance vectors in the observation"),
    "observation.previous_action": (1, "uarl/rl/encoder.py PreviousAction: the agent's previous action in its observation"),
    "common_random_numbers": (1, "uarl/rl/crn.py and its use in uarl/rl/train.py, algos.py: per-episode env seeds, "
                                 "the exploration noise stream, the estimator's private torch stream, episode_seed logged"),
    "evaluation": (1, "uarl/rl/competence.py: the deterministic evaluation episodes of a final policy (seeds, maps, "
                      "what evaluation.csv holds)"),
    "training_loop": (1, "uarl/rl/train.py run() and RunLogger: seeding, env construction, callbacks, what a run logs"),
    "risk_study": (1, "uarl/procedures/risk_study.py and the make() of notebooks/04_risk_signals and 06_policy_signals: rollout "
                      "policies, scoring, AUROC, gain, cost, the tables they write"),
}
"""Component -> (declared behaviour version, what it covers)."""


def versions(components) -> dict[str, int]:
    """The declared version of each named component (an unknown name is an error)."""
    unknown = sorted(set(components) - set(COMPONENTS))
    if unknown:
        raise KeyError(f"{unknown}: not a declared behaviour component; declared: {sorted(COMPONENTS)} (uarl/behaviour.py)")
    return {c: COMPONENTS[c][0] for c in sorted(set(components))}


def estimator(name: str) -> str:
    return f"estimator.{name}"


# The components each artifact kind depends on (besides the identities of what it reads).
DATASET = ("scenario", "expert", "demonstrations")
IMITATION = ("il_network", "il_training")
MC_EVALUATION = ("il_network", "mc_dropout", "table1")
CALIBRATION = ("il_network", "mc_dropout", "calibration", "estimator.mc_dropout", "estimator.untrained")
PERCEPTION = ("scenario", "expert", "affordances", "perception")


def perception(affordances: str = "ego") -> tuple[str, ...]:
    """The perception network's components: those of ``PERCEPTION`` and the lane-frame set's where it reads it."""
    return PERCEPTION + ((f"affordances.{affordances}",) if affordances != "ego" else ())


def rl_run(estimator_name: str | None, encoder: str, algo: str = "ddpg", *, estimator_components: tuple[str, ...] = (),
           previous_action: bool = False,
           evaluation: bool = False, common_random_numbers: bool = False, history: int = 1,
           lagrangian: bool = False, affordances: str = "ego", demonstrations: bool = False) -> tuple[str, ...]:
    """What one RL run does depends on: the scenario, the reward, its estimator (if any), the
    encoder, the algorithm and the training loop (which also fixes what it logs); the previous
    action in the observation and the final policy's evaluation where the run has them."""
    out = ["scenario", "reward", encoders.get(encoder).component, f"algo.{algo}", "training_loop"]
    if previous_action:
        out.append("observation.previous_action")
    if history > 1:
        out.append("observation.history")
    if lagrangian:
        out.append("algo.lagrangian")
    if demonstrations:  # the run reads them (their identity follows from its own parameters: uarl.rl.demos.params)
        out += ["algo.demonstrations", "demonstrations.rl", "expert"]
    if common_random_numbers:
        out.append("common_random_numbers")
    if evaluation:
        out += ["evaluation", "expert"]
    if estimator_name is not None:  # its own component and those it declares (``Estimator.components``)
        out.append(estimator(estimator_name))
        out += list(estimator_components)
    enc = encoders.get(encoder)
    out += list(enc.components)
    if enc.affordances and affordances != "ego":
        out.append(f"affordances.{affordances}")
    return tuple(sorted(set(out)))


# --------------------------------------------------------------------------------------
# Parameters in an identity: options added later enter only where they change behaviour
# --------------------------------------------------------------------------------------
NEUTRAL = "identity_neutral"


def neutral(default, *, old=None, **field_kwargs):
    """A pydantic ``Field`` for an option added after records exist: while it holds ``old``
    (the value that reproduces the behaviour from before the option existed; its default if
    not given) it is left out of every identity, so adding it keeps every key."""
    return Field(default, json_schema_extra={NEUTRAL: canonical(default if old is None else old)}, **field_kwargs)


def neutral_old(field) -> tuple[bool, object]:
    """(True, the canonical value that reproduces the behaviour from before) for an option declared with
    ``neutral``; (False, None) for any other field."""
    extra = field.json_schema_extra if isinstance(field.json_schema_extra, dict) else {}
    return NEUTRAL in extra, extra.get(NEUTRAL)


def identity(obj, exclude: frozenset | set = frozenset()):
    """``obj`` (a pydantic model, or a structure of them) as its identity sees it: its JSON
    dump without the fields that hold their neutral value (``neutral``). A model may define
    ``__identity__()`` to say how its parts enter (e.g. an estimator's validated parameters)."""
    if isinstance(obj, BaseModel):
        if hasattr(obj, "__identity__") and not exclude:
            return obj.__identity__()
        return fields_identity(obj, exclude)
    if isinstance(obj, (list, tuple)):
        return [identity(v) for v in obj]
    if isinstance(obj, dict):
        return {k: identity(v) for k, v in obj.items()}
    return canonical(obj)


def fields_identity(obj, exclude: frozenset | set = frozenset()) -> dict:
    """A pydantic model's fields as ``identity`` sees them (without ``exclude`` and neutral values)."""
    out = {}
    for name, f in type(obj).model_fields.items():
        if name in exclude:
            continue
        value = getattr(obj, name)
        declared, old = neutral_old(f)
        if declared and canonical(obj.model_dump(mode="json", include={name})[name]) == old:
            continue
        out[name] = identity(value)
    return out
