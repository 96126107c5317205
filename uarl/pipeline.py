"""The artifacts of the study and their identities, in data-flow order.

Each function returns the ``Artifact`` of one stage for a validated ``Study``: its
effective parameters (``uarl.behaviour.identity``: options added later enter only where they
change behaviour), the identities of the artifacts it reads and the behaviour components whose
declared versions make it (``uarl.behaviour``). A notebook asks for the artifact, reuses it if it is valid and builds it
otherwise; a later notebook asks for the same artifact (same function, same study) and so
reads exactly what the parameters name, never a leftover of other parameters.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

from uarl import artifacts, encoders
from uarl import behaviour as B
from uarl.artifacts import Artifact, digest
from uarl.behaviour import identity
from uarl.config import Condition, Study
from uarl.paths import Paths
from uarl.risk.estimators import REGISTRY

MADE_BY = {"dataset": "01_data", "imitation": "02_imitation", "mc_evaluation": "03_mc_dropout",
           "risk_calibration": "03_mc_dropout", "risk_signal_study": "04_risk_signals", "ddpg_run": "05_train",
           "policy_signal_study": "06_policy_signals", "competence_reference": "08_competence", "perception": "perception"}
"""The notebook that makes each kind of artifact."""


def _artifact(P: Paths, root, name: str, kind: str, params: dict, inputs: dict, components, seed: int) -> Artifact:
    return Artifact(root=root, name=name, kind=kind, params=params, inputs=inputs, behaviour=B.versions(components), seed=seed,
                    profile=P.profile, require_clean=P.require_clean,
                    made_by=(f"python -m uarl.perception build --profile {P.profile}" if kind == "perception" else
                             f"notebooks/{MADE_BY[kind]} (python -m uarl.notebook {MADE_BY[kind]} --profile {P.profile})"))


def _signal_components(signals) -> list[str]:
    out = ["il_network", "mc_dropout"]
    for s in signals:
        out.append(B.estimator(s.estimator))
    return out


def dataset_params(study: Study) -> dict:
    d = study.data
    return {"seed": study.seed, "maps": list(study.env.all_maps), "image_size": study.env.image_size,
            "env": study.env.env_kwargs(d.duration), "episodes_per_map": d.episodes_per_map,
            "T_straight": d.T_straight, "p_straight": d.p_straight}


def imitation_params(study: Study) -> dict:
    return {"seed": study.seed, "heldout_map": study.env.heldout_map, **identity(study.il, exclude={"device", "workers"})}


def perception_params(study: Study) -> dict:
    """What determines the perception network: the scenario, the rollouts and the training (not where or how fast)."""
    return {"seed": study.seed, "train_maps": list(study.env.train_maps), "heldout_map": study.env.heldout_map,
            "image_size": study.env.image_size, "env": study.env.env_kwargs(study.perception.duration),
            **identity(study.perception, exclude={"workers", "threads", "device", "duration"})}


def perception(study: Study, P: Paths) -> Artifact:
    """The perception network (``uarl.perception``): its rollouts, weights and held-out metrics."""
    return _artifact(P, P.root / "perception", "perception", "perception", perception_params(study), {},
                     B.perception(study.perception.affordances), study.seed)


def calibration_params(study: Study) -> dict:
    return {"seed": study.seed, **identity(study.calibration)}


def calibration_components(study: Study) -> tuple[str, ...]:
    """The behaviour components of the calibration: ``FastMC``'s too where it computes the bank."""
    return (*B.CALIBRATION, *REGISTRY[study.calibration.estimator].calibration_components)


def upstream_key(study: Study) -> str:
    """What the study's parameters say of the artifacts its runs read (data, IL networks,
    calibration): their parameters and behaviour versions, not their content, so the same on
    every machine. ``uarl.records`` maps it to the inputs' identities the committed runs used."""
    return digest({"dataset": [dataset_params(study), B.versions(B.DATASET)],
                   "imitation": [imitation_params(study), B.versions(B.IMITATION)],
                   "calibration": [calibration_params(study), B.versions(calibration_components(study))]})[:12]


def dataset(study: Study, P: Paths) -> Artifact:
    return _artifact(P, P.data, "demos", "dataset", dataset_params(study), {}, B.DATASET, study.seed)


def imitation(study: Study, P: Paths, data: Artifact) -> Artifact:
    return _artifact(P, P.imitation, "il", "imitation", imitation_params(study), {"dataset": data.content_hash},
                     B.IMITATION, study.seed)


def mc_evaluation(study: Study, P: Paths, data: Artifact, il: Artifact) -> Artifact:
    params = {"seed": study.seed, **identity(study.table1)}
    return _artifact(P, P.mc, "table1", "mc_evaluation", params,
                     {"dataset": data.content_hash, "imitation": il.content_hash}, B.MC_EVALUATION, study.seed)


def calibration(study: Study, P: Paths, data: Artifact, il: Artifact) -> Artifact:
    return _artifact(P, P.calibration, "calibration", "risk_calibration", calibration_params(study),
                     {"dataset": data.content_hash, "imitation": il.content_hash}, calibration_components(study), study.seed)


def signal_needs(signals) -> set[str]:
    """The artifacts the risk study's signals read beyond the IL networks and the calibration ("dataset")."""
    return {n for s in signals for n in REGISTRY[s.estimator].needs_of(s.params)} - {"imitation", "calibration"}


def _signal_inputs(signals, data: Artifact | None) -> dict:
    if "dataset" not in signal_needs(signals):
        return {}
    if data is None:
        raise ValueError("a risk-study signal reads the dataset (01_data): give its artifact")
    return {"dataset": data.content_hash}


def risk_study(study: Study, P: Paths, data: Artifact, il: Artifact, calib: Artifact) -> Artifact:
    params = {"seed": study.seed, "env": identity(study.env), **identity(study.risk_study)}
    components = ["scenario", "expert", "risk_study", *_signal_components(study.risk_study.signals)]
    return _artifact(P, P.risk_study, "signals", "risk_signal_study", params,
                     {"imitation": il.content_hash, "calibration": calib.content_hash,
                      **_signal_inputs(study.risk_study.signals, data)}, components, study.seed)


def policy_signals(study: Study, P: Paths, il: Artifact, calib: Artifact, runs: list, data: Artifact | None = None) -> Artifact:
    """The risk-signal study on the trained DDPG policies' own trajectories (after 05_train); ``data``: the
    dataset, where a signal reads it (``signal_needs``)."""
    params = {"seed": study.seed, "env": identity(study.env), "noise": study.algo.action_noise,
              **identity(study.risk_study, exclude={"policies", "episodes_per_map", "cost_calls"})}
    inputs = {"imitation": il.content_hash, "calibration": calib.content_hash,
              **_signal_inputs(study.risk_study.signals, data),
              **{r.artifact.dir.name: r.artifact.content_hash for r in runs}}
    components = ["scenario", "risk_study", f"encoder.{study.algo.encoder}", f"algo.{study.algo.name}",
                  *_signal_components(study.risk_study.signals),
                  *(["observation.previous_action"] if study.algo.previous_action else [])]
    return _artifact(P, P.risk_study, "policy_signals", "policy_signal_study", params, inputs, components, study.seed)


def competence_reference(study: Study, P: Paths, il, root: Path | None = None) -> Artifact:
    """The reference policies (expert, IL steering with a speed controller, random) on the fixed evaluation episodes.
    ``il``: the IL artifact, or a record's input known by its identity (``uarl.records``); ``root``: where the
    artifact lives (default the build's ``competence/``; its committed copy: ``uarl.records.reference_root``)."""
    params = {"env": identity(study.env), "duration": study.run.duration, **identity(study.competence)}
    return _artifact(P, root or P.root / "competence", "reference", "competence_reference", params,
                     {"imitation": input_identity(il)}, ["scenario", "expert", "evaluation", "il_network"], study.seed)


def input_names(condition: Condition, encoder: str) -> tuple[str, ...]:
    """The artifacts a run reads: its risk estimator's, the IL networks for ``encoder: il_features``, the
    perception network for ``encoder: perception``."""
    needs = set(REGISTRY[condition.risk.estimator].needs_of(condition.risk.params)) if condition.risk is not None else set()
    needs |= set(encoders.get(encoder).needs)
    return tuple(sorted(needs))


def run_inputs(condition: Condition, il: Artifact | None, calib: Artifact | None, encoder: str,
               perception: Artifact | None = None) -> dict[str, Artifact]:
    named = {"imitation": il, "calibration": calib, "perception": perception}
    return {n: named[n] for n in input_names(condition, encoder)}


def input_identity(a) -> str:
    """What an RL run records of an input artifact: a hash of its meaning, the same on every machine.

    For the IL networks that is the members' weights (every tensor's name, dtype, shape and
    bytes, in ``state_dict`` order) with the split and the metrics, not the files' bytes: a
    ``torch.save`` archive carries the name of the temporary file it was written to and the
    training histories hold wall times, so two trainings with bit-identical weights have different
    content hashes (measured: a fresh-clone smoke build against this machine's). Every other
    input (the risk calibration: plain arrays and numbers) records its content hash. A committed
    run record (``uarl.records``) thus matches a rebuilt IL artifact exactly when its weights do.
    Cached next to the artifact, keyed by its content hash."""
    if not isinstance(a, Artifact):  # a record's input, known only by the identity it names
        return a.content_hash
    if a.kind not in ("imitation", "perception"):  # the perception network: by its weights too
        return a.content_hash
    content = a.content_hash  # verifies the artifact
    cache = Path(a.root) / f".{a.dir.name}.identity.json"
    try:
        cached = artifacts.read_json(cache)
        if cached.get("content_hash") == content:
            return cached["identity"]
    except (FileNotFoundError, ValueError):
        pass
    import torch

    h = hashlib.sha256()
    files = a.manifest()["files"]
    for name in sorted(files):
        if name.endswith(".pt") and (name.startswith("member_") or a.kind == "perception"):
            state = torch.load(a.path(name), map_location="cpu", weights_only=False)["state_dict"]
            h.update(name.encode())
            for k, v in state.items():
                t = v.detach().cpu().contiguous()
                h.update(f"{k}|{t.dtype}|{tuple(t.shape)}".encode())
                h.update(t.numpy().tobytes() if t.dtype != torch.bfloat16 else t.view(torch.int16).numpy().tobytes())
        elif not name.startswith("history_"):
            h.update(f"{name}|{files[name]}".encode())
    identity = "weights:" + h.hexdigest()
    artifacts.write_json(cache, {"content_hash": content, "identity": identity})
    return identity


def rl_run(study: Study, P: Paths, condition: Condition, seed: int, inputs: dict[str, Artifact]) -> Artifact:
    """One RL run (any algorithm of ``uarl.rl.algos``): (condition, seed) and every parameter that changes what it logs."""
    params = rl_run_params(study, condition, seed)
    hashes = {k: input_identity(a) for k, a in sorted(inputs.items())}
    est = condition.risk.estimator if condition.risk is not None else None
    components = B.rl_run(est, study.algo.encoder, study.algo.name,
                          estimator_components=REGISTRY[est].components if est is not None else (),
                          previous_action=study.algo.previous_action,
                          evaluation=study.run.eval_episodes_per_map > 0,
                          common_random_numbers=study.run.common_random_numbers, history=study.algo.history,
                          lagrangian=study.algo.lagrangian is not None, affordances=study.perception.affordances,
                          demonstrations=study.algo.demonstrations is not None)
    return _artifact(P, P.rl, f"{condition.name}_seed{seed}", "ddpg_run", params, hashes, components, int(seed))


RUN_NOT_IN_IDENTITY = frozenset({"seeds", "workers", "device", "backend", "ray_address", "random_episodes_per_map",
                                  "one_kind_per_seed"})
"""``run`` options that change where or how fast a run goes, or which runs there are, never what one run does."""


def rl_run_params(study: Study, condition: Condition, seed: int) -> dict:
    """The effective parameters of one run, as its identity sees them."""
    out = {"seed": int(seed), "condition": identity(condition), "env": identity(study.env),
           "reward": identity(study.reward), "ddpg": identity(study.algo),  # the section's first name, kept: same keys
           "run": identity(study.run, exclude=RUN_NOT_IN_IDENTITY)}
    if encoders.get(study.algo.encoder).simulator and study.perception.affordances != "ego":
        out["affordances"] = study.perception.affordances  # the set it observes (perception: the network's identity)
    return out


@dataclass(frozen=True)
class RunSpec:
    """One RL run: a condition of the study, a seed, its artifact and the folders of the artifacts it reads."""

    study: Study
    condition: Condition
    seed: int
    artifact: Artifact
    input_dirs: dict = field(default_factory=dict)
    """"imitation" / "calibration" -> folder of that (verified) artifact."""
    record_root: Path | None = None
    """Folder of committed run records (``uarl.records``), or None."""

    @property
    def name(self) -> str:
        return self.artifact.name

    @property
    def algo(self) -> str:
        """The run's algorithm (``uarl.rl.algos``)."""
        return self.study.algo.name

    @property
    def env_maps(self) -> list[str]:
        maps = self.study.env.train_maps
        return [maps[i % len(maps)] for i in range(self.study.run.n_envs)]

    def coefficients(self):
        from uarl.rl.reward import RewardCoefficients

        r = self.study.reward
        return RewardCoefficients(l_task=r.l_task, l_coll=r.l_coll, l_risk=self.condition.l_risk)


def specs(study: Study, P, il: Artifact | None = None, calib: Artifact | None = None,
          perception: Artifact | None = None) -> list[RunSpec]:
    """Every condition x seed of the study, in the order of the parameters."""
    out = []
    for c in study.conditions:
        inputs = run_inputs(c, il, calib, study.algo.encoder, perception)
        for name, a in inputs.items():
            if a is None:
                why = (f"condition {c.name!r} ({c.risk.estimator})" if c.risk is not None and name != "perception"
                       else f"algo.encoder={study.algo.encoder!r}")
                raise ValueError(f"{why} needs the {name} artifact")
            a.manifest()  # missing or corrupt: fail now, before any training
        for seed in study.seeds_of(c):
            out.append(RunSpec(study, c, int(seed), rl_run(study, P, c, seed, inputs),
                               {n: str(a.dir) for n, a in inputs.items()}, getattr(P, "records", None)))
    return out
