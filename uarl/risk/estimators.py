"""Risk estimators: a batch of camera images plus each state's ``info`` -> a risk factor g >= 0.

The reward's risk term is ``l_risk * v^2 * g``; the paper's ``g = tanh(sqrt(Var))`` with Var
the IL network's MC-dropout variance is one estimator among several, so that the study
can run controls:

============== ==================================================================== =========
name           g                                                                    reads
============== ==================================================================== =========
mc_dropout     tanh(sqrt(Var)), Var of N MC-dropout passes (every dropout layer)    IL
mc_dropout_last tanh(sqrt(Var)), dropout only in the last stage and the head; the   IL
               deterministic prefix runs once for all N passes (cheaper; validated
               by the risk-signal study, not assumed equivalent)
mc_dropout_fast tanh(sqrt(Var)), the same MC dropout in fewer operations and other      IL
               numerics (BatchNorm folded, the part before the first dropout once,
               numpy masks, bf16 convolutions; ``FastMC``): ~2.7x cheaper here, its
               own signal in 04 beside mc_dropout
ensemble       tanh(sqrt(Var)), Var of the K ensemble members' predictions           IL
constant       placebo: the calibrated mean g of mc_dropout (no information)        calib.
shuffled       placebo: g drawn from a bank of mc_dropout g of other states         calib.
untrained      placebo: MC dropout of a randomly initialised network of the same    calib.
               architecture, rescaled to the calibrated mean g
oracle         positive control (privileged): tanh(ttc_scale / time to collision)   -
mahalanobis    single pass: the squared Mahalanobis distance d2 of the frozen IL    IL, data
               network's pooled features (the RL encoder's 256 numbers) from their
               Gaussian fit on the IL training states (Ledoit-Wolf covariance);
               g = gain * tanh(sqrt(d2 / dim)). A risk-study signal (04, 06) only:
               it joins the RL conditions once 04 shows it carries the signal
============== ==================================================================== =========

Every estimator returns ``RiskOutput(g, signal)``: ``signal`` is the raw quantity
(a variance, a time to collision) for the logs and the risk-signal study. The
calibration (``calibration.json`` + ``bank.npz``, made by 03_mc_dropout) is mc_dropout's g
on the IL validation states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, ClassVar, Literal, NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from uarl.behaviour import neutral
from uarl.imitation import MC_N, MC_P
from uarl.imitation.features import ILFeatures
from uarl.numbers import DropoutP, Int, PosInt, PosReal
from uarl.plumbing import device
from uarl.plumbing import device as pick
from uarl.precision import resolve_dtype

CALIBRATION, BANK = "calibration.json", "bank.npz"


class RiskOutput(NamedTuple):
    g: np.ndarray
    """(B,) risk factors >= 0 used as ``l_risk * v^2 * g``."""
    signal: np.ndarray
    """(B,) the raw signal (variance, time to collision, ...)."""


class _Params(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


@dataclass
class RiskContext:
    """What estimators may read: the IL artifact's folder, the calibration, a seed, a device."""

    il_dir: Path | None = None
    calibration_dir: Path | None = None
    dataset_dir: Path | None = None
    seed: int = 0
    device: str = "auto"
    _calibration: dict | None = field(default=None, repr=False)

    def calibration(self) -> dict:
        if self._calibration is None:
            from uarl import artifacts

            if self.calibration_dir is None:
                raise ValueError("this estimator needs the risk calibration (made by 03_mc_dropout)")
            cal = artifacts.read_json(Path(self.calibration_dir) / CALIBRATION)
            with np.load(Path(self.calibration_dir) / BANK) as z:
                cal["bank"] = z["g"]
            self._calibration = cal
        return self._calibration


class Estimator:
    """Base class: ``estimator(images, infos) -> RiskOutput``."""

    name: ClassVar[str]
    needs: ClassVar[tuple[str, ...]] = ()
    """Artifacts the estimator reads: "imitation" and/or "calibration"."""

    @classmethod
    def needs_of(cls, params: dict) -> tuple[str, ...]:
        """The artifacts it reads with these parameters (its identity names exactly these)."""
        return cls.needs
    precisions: ClassVar[tuple[str, ...]] = ("float32",)
    """The precisions it can compute in (``calibration.dtype``): more than one, and ``auto`` picks by machine."""
    calibration_components: ClassVar[tuple[str, ...]] = ()
    """The behaviour components a calibration bank computed by it adds (``pipeline.calibration_components``)."""
    role: ClassVar[str] = "treatment"
    """A condition's role in the study when it uses this estimator and declares none (``Condition.role``)."""
    runs_network: ClassVar[bool] = False
    """It runs an image network on every scored state (the IL network or one of its architecture): its
    transitions cost what ``prereg.ms_per_transition_il`` says, not ``ms_per_transition``."""
    Params: ClassVar[type[_Params]] = _Params
    in_rl: ClassVar[bool] = True
    """A condition of the RL study may use it (False: a risk-study signal only, ``RiskStudyConfig.signals``)."""
    components: ClassVar[tuple[str, ...]] = ()
    """The behaviour components (``uarl.behaviour``) besides its own ``estimator.<name>`` whose versions determine
    its output: ``il_network`` for every estimator that runs the IL network or its architecture, ``mc_dropout``
    for MC dropout's passes. A run's identity takes them from here; nothing outside this registry matches names."""
    stochastic: ClassVar[bool] = False
    """Its signal is a random draw from torch's current stream (MC dropout's masks): seeded again, it gives
    another draw of the same estimator (04's ``risk_study.signal_draws``)."""

    def __init__(self, params: dict, ctx: RiskContext) -> None:
        self.params = self.Params(**params)
        self.ctx = ctx

    def __call__(self, images: np.ndarray, infos: list[dict]) -> RiskOutput:
        raise NotImplementedError


REGISTRY: dict[str, type[Estimator]] = {}


def register(cls: type[Estimator]) -> type[Estimator]:
    REGISTRY[cls.name] = cls
    return cls


def build(estimator: str, params: dict, ctx: RiskContext) -> Estimator:
    if estimator not in REGISTRY:
        raise ValueError(f"estimator={estimator!r} is not a risk estimator; allowed: {sorted(REGISTRY)}")
    return REGISTRY[estimator](params, ctx)


def g_of_variance(var: np.ndarray) -> np.ndarray:
    """The paper's mapping of a variance to a risk factor: tanh(sqrt(Var))."""
    var = np.asarray(var, dtype=np.float64)
    if not np.all(np.isfinite(var)):
        raise ValueError(f"non-finite variance {var[~np.isfinite(var)][:3]}: the risk factor would be NaN")
    return np.tanh(np.sqrt(np.maximum(var, 0.0)))


def _load_il(ctx: RiskContext, member: int = 0):
    from uarl.imitation.train import load_member
    if ctx.il_dir is None:
        raise ValueError("this estimator needs the IL networks (made by 02_imitation)")
    return load_member(ctx.il_dir, member, device=device(ctx.device))[0]


class _MC(_Params):
    p: DropoutP = MC_P
    N: Annotated[Int, Field(ge=2)] = MC_N
    fold_bn: bool = neutral(False)
    """Each BatchNorm folded into the convolution before it (``uarl.imitation.model.fold_batchnorm``): the same
    function in eval mode up to float rounding, ~1.3x faster on CPU. Other numerics: other g values."""


@register
class MCDropout(Estimator):
    name = "mc_dropout"
    components = ("il_network", "mc_dropout")
    runs_network = True
    stochastic = True
    needs = ("imitation",)
    Params = _MC
    last_stage_only = False

    def __init__(self, params: dict, ctx: RiskContext) -> None:
        super().__init__(params, ctx)
        self.model = _load_il(ctx)
        if self.params.fold_bn:
            from uarl.imitation.model import fold_batchnorm

            self.model = fold_batchnorm(self.model)

    def variance(self, images: np.ndarray) -> np.ndarray:
        from uarl.imitation.uncertainty import MCConfig, mc_predict

        cfg = MCConfig(self.params.p, self.params.N)
        return mc_predict(self.model, images, cfg, batch_size=max(len(images), 1), last_stage_only=self.last_stage_only)[1]

    def __call__(self, images, infos) -> RiskOutput:
        var = self.variance(images)
        return RiskOutput(g_of_variance(var), var)


class _MCFast(_Params):
    p: DropoutP = MC_P
    N: Annotated[Int, Field(ge=2)] = MC_N
    dtype: Literal["auto", "bfloat16", "float32"] = "auto"
    """The convolutions' precision (``bfloat16``: AVX512 / AMX CPUs and CUDA; ``float32``: any machine; ``auto``:
    bfloat16 where this machine has bf16 units, else float32, resolved when the parameters are validated, so
    the identity names the precision computed in: ``uarl.precision.resolve_dtype``)."""
    compile: bool = neutral(False)
    """The N passes compiled by ``torch.compile`` (inductor, weights frozen; a C compiler at run time, ~10 s
    per input shape): the same function up to rounding, ~1.5x faster here. Other numerics: other g values."""

    @model_validator(mode="after")
    def _resolved(self) -> "_MCFast":
        object.__setattr__(self, "dtype", resolve_dtype(self.dtype))
        return self


@register
class MCDropoutFast(Estimator):
    """``mc_dropout`` in fewer operations (``uarl.imitation.uncertainty.FastMC``): BatchNorm folded, the
    stem and first block once per image, numpy dropout masks seeded from torch's stream, bf16
    convolutions. Other numerics and masks: a signal of its own, validated beside mc_dropout in 04."""

    name = "mc_dropout_fast"
    components = ("il_network", "mc_dropout")
    precisions = ("float32", "bfloat16")
    calibration_components = ("estimator.mc_dropout_fast",)
    runs_network = True
    stochastic = True
    needs = ("imitation",)
    Params = _MCFast

    def __init__(self, params: dict, ctx: RiskContext) -> None:
        from uarl.imitation.uncertainty import FastMC

        super().__init__(params, ctx)
        self.mc = FastMC(_load_il(ctx), self.params.p, self.params.N, self.params.dtype, self.params.compile)

    def variance(self, images: np.ndarray) -> np.ndarray:
        return self.mc.predict(images)[1]

    def __call__(self, images, infos) -> RiskOutput:
        return RiskOutput(g_of_variance(v := self.variance(images)), v)


@register
class MCDropoutLast(MCDropout):
    name = "mc_dropout_last"
    last_stage_only = True


class _Ensemble(_Params):
    K: Annotated[Int, Field(ge=2)] = 5


@register
class Ensemble(Estimator):
    name = "ensemble"
    components = ("il_network", "mc_dropout")
    runs_network = True
    needs = ("imitation",)
    Params = _Ensemble

    def __init__(self, params: dict, ctx: RiskContext) -> None:
        super().__init__(params, ctx)
        self.models = [_load_il(ctx, k) for k in range(self.params.K)]

    def __call__(self, images, infos) -> RiskOutput:
        from uarl.imitation.train import predict_batch

        preds = np.stack([predict_batch(m, images) for m in self.models])
        var = preds.var(axis=0, ddof=1)
        return RiskOutput(g_of_variance(var), var)


class _Constant(_Params):
    g: PosReal | None = neutral(None)
    """The constant g; None: the calibrated mean g of mc_dropout on IL validation states (the
    first study's). The second edition sets it to the aware agent's on-policy mean g (a pilot's)."""


@register
class Constant(Estimator):
    name = "constant"
    role = "dose"
    needs = ("calibration",)
    Params = _Constant

    @classmethod
    def needs_of(cls, params: dict) -> tuple[str, ...]:
        return () if cls.Params(**params).g is not None else cls.needs  # a given g reads no calibration

    def __call__(self, images, infos) -> RiskOutput:
        value = self.params.g if self.params.g is not None else self.ctx.calibration()["mean_g"]
        g = np.full(len(images), float(value))
        return RiskOutput(g, g.copy())


@register
class Shuffled(Estimator):
    name = "shuffled"
    role = "placebo"
    needs = ("calibration",)

    def __init__(self, params: dict, ctx: RiskContext) -> None:
        super().__init__(params, ctx)
        self.rng = np.random.default_rng([ctx.seed, 0x5F])

    def __call__(self, images, infos) -> RiskOutput:
        bank = self.ctx.calibration()["bank"]
        g = bank[self.rng.integers(len(bank), size=len(images))].astype(np.float64)
        return RiskOutput(g, g.copy())


@register
class Untrained(Estimator):
    name = "untrained"
    components = ("il_network", "mc_dropout")
    runs_network = True
    stochastic = True
    role = "placebo"
    needs = ("calibration",)

    def __init__(self, params: dict, ctx: RiskContext) -> None:
        super().__init__(params, ctx)
        cal = ctx.calibration()
        self.model = untrained_network(cal["architecture"], cal["untrained_seed"], ctx.device)
        self.cfg = (cal["p"], cal["N"])
        self.scale = float(cal["untrained_scale"])

    def __call__(self, images, infos) -> RiskOutput:
        from uarl.imitation.uncertainty import MCConfig, mc_predict

        var = mc_predict(self.model, images, MCConfig(*self.cfg), batch_size=max(len(images), 1))[1]
        return RiskOutput(self.scale * g_of_variance(var), var)


def untrained_network(architecture: dict, seed: int, device: str = "auto"):
    """A randomly initialised network of the IL architecture (the same seed, the same weights)."""
    import torch

    from uarl.imitation.model import ResNet18Dropout
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = ResNet18Dropout(architecture["dropout"], in_channels=architecture["in_channels"],
                                image_size=architecture["image_size"], width=architecture["width"])
    return model.to(pick(device)).eval()


class _Oracle(_Params):
    ttc_scale: PosReal = 1.0
    """Seconds: g = tanh(ttc_scale / ttc), 0.76 at ttc = ttc_scale, 0 with nothing closing in."""
    gain: PosReal = neutral(1.0)
    """g is multiplied by this: sets the oracle's on-policy dose (its mean g on the agent's own
    states) to the placebo's, so that it differs from the speed penalty only in where it puts it."""


@register
class Oracle(Estimator):
    name = "oracle"
    role = "positive_control"
    Params = _Oracle

    def __call__(self, images, infos) -> RiskOutput:
        ttc = np.array([float(i["ttc"]) for i in infos], dtype=np.float64)
        with np.errstate(divide="ignore"):
            g = np.tanh(self.params.ttc_scale / np.maximum(ttc, 1e-6))
        if self.params.gain != 1.0:
            g = self.params.gain * g
        return RiskOutput(g, ttc)


class _Mahalanobis(_Params):
    max_states: PosInt = 20_000
    """At most this many IL training states (drawn with the context's seed) fit the feature Gaussian."""
    gain: PosReal = 1.0
    """g is multiplied by this (a dose to be matched on-policy before any RL use)."""


@register
class Mahalanobis(Estimator):
    """One deterministic pass of the IL network's prefix and a quadratic form: the density of a state's
    features under a Gaussian fitted to the IL training states' features (``sklearn.covariance.LedoitWolf``:
    256 dimensions from ~10^4 states need the shrinkage). Far from the demonstrations = uncertain."""

    name = "mahalanobis"
    components = ("il_network",)
    runs_network = True
    needs = ("imitation", "dataset")
    in_rl = False
    Params = _Mahalanobis

    def __init__(self, params: dict, ctx: RiskContext) -> None:
        super().__init__(params, ctx)

        if ctx.il_dir is None or ctx.dataset_dir is None:
            raise ValueError("estimator 'mahalanobis' needs the IL networks (02_imitation) and their dataset (01_data)")
        self.features = ILFeatures(ctx.il_dir, ctx.device)
        self.mean, self.precision = fit_feature_gaussian(self.features, ctx.dataset_dir, ctx.il_dir,
                                                         self.params.max_states, ctx.seed)

    def distance2(self, features: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distance of each row of ``features`` (B, dim)."""
        d = np.asarray(features, dtype=np.float64) - self.mean
        return np.einsum("ij,jk,ik->i", d, self.precision, d)

    def __call__(self, images, infos) -> RiskOutput:
        d2 = self.distance2(self.features(images))
        return RiskOutput(self.params.gain * np.tanh(np.sqrt(np.maximum(d2, 0.0) / len(self.mean))), d2)


def fit_feature_gaussian(features, dataset_dir, il_dir, max_states: int, seed: int, chunk: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """Mean and Ledoit-Wolf precision of ``features(images)`` over (at most ``max_states`` of) the IL
    training split (``splits.npz`` of the IL artifact; images of its dataset)."""
    from sklearn.covariance import LedoitWolf

    from uarl.imitation.train import SPLITS
    from uarl.scenario import data

    with np.load(Path(il_dir) / SPLITS) as z:
        train = np.asarray(z["train"])
    if len(train) > max_states:
        train = np.sort(np.random.default_rng([seed, 0x4D]).choice(train, size=max_states, replace=False))
    images = data.load_images(dataset_dir)
    f = np.concatenate([features(images[train[i : i + chunk]]) for i in range(0, len(train), chunk)]).astype(np.float64)
    lw = LedoitWolf().fit(f)
    return lw.location_, lw.precision_


CALIBRATION_ESTIMATORS = ("mc_dropout", "mc_dropout_fast")


def calibrate(model, images: np.ndarray, p: float, N: int, untrained_seed: int, batch_size: int = 256,
              estimator: str = "mc_dropout", dtype: str = "bfloat16") -> tuple[dict, np.ndarray]:
    """The MC estimator's g on ``images`` (the bank), its mean, and the untrained placebo's rescaling.

    ``estimator`` (``calibration.estimator``): ``mc_dropout`` (``mc_predict``, float32) or ``mc_dropout_fast``
    (``FastMC`` in ``dtype``, batches of 16 images: the default aware condition's forward, so that the
    placebos are calibrated with the forward they stand in for). Only the latter writes ``estimator`` (and a
    ``dtype`` other than bfloat16) into the info, so a ``mc_dropout`` calibration's content is the one every
    committed run read."""
    from uarl.imitation.uncertainty import FastMC, MCConfig, mc_predict

    if estimator not in CALIBRATION_ESTIMATORS:
        raise ValueError(f"calibration.estimator={estimator!r}: allowed {list(CALIBRATION_ESTIMATORS)}")

    def variance(net) -> np.ndarray:
        if estimator == "mc_dropout":
            return mc_predict(net, images, MCConfig(p, N), batch_size=batch_size)[1]
        mc = FastMC(net, p, N, dtype)
        return np.concatenate([mc.predict(images[i:i + 16])[1] for i in range(0, len(images), 16)])

    g = g_of_variance(variance(model))
    arch = {"in_channels": model.in_channels, "image_size": model.image_size, "width": model.width, "dropout": model.dropout}
    raw = untrained_network(arch, untrained_seed, str(next(model.parameters()).device))
    g_u = g_of_variance(variance(raw))
    mean_g, mean_u = float(g.mean()), float(g_u.mean())
    info = {"p": p, "N": N, "n_states": int(len(images)), "mean_g": mean_g, "sd_g": float(g.std()),
            "architecture": arch, "untrained_seed": int(untrained_seed), "untrained_mean_g_raw": mean_u,
            "untrained_scale": mean_g / mean_u if mean_u > 0 else math.nan,
            **({"estimator": estimator} if estimator != "mc_dropout" else {}),
            **({"dtype": dtype} if estimator != "mc_dropout" and dtype != "bfloat16" else {})}
    return info, g.astype(np.float32)
