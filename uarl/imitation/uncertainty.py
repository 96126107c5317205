"""Monte-Carlo dropout (the paper's Algorithm 1) and the metrics of Table I.

``mc_predict`` runs the N stochastic passes of a batch of images as one forward: the
deterministic stem runs once, its output is repeated N times along the batch, and the
rest of the network (every dropout layer active, BatchNorm in inference mode) runs on the
N x B stack. It returns the mean and the **unbiased** variance (correction 1, the
paper's appendix) of the N outputs. ``mc_predict_loop`` is Algorithm 1 as written: N
separate forward passes; both estimate the same distribution (tests).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import torch

from uarl.imitation import MC_N, MC_P, PAPER_CONFIGS  # noqa: F401 - declared in uarl.imitation (Table I, the RL stage)
from uarl.imitation.model import ResNet18Dropout, as_input, check_dropout, dropout_rate, mc_dropout

VARIANCE_FLOOR = 1e-6
"""Variances are clamped to at least this before the log in the NLLs (a zero variance,
e.g. with p = 0, would give an infinite NLL). Same role as GaussianNLLLoss's ``eps``."""



@dataclass(frozen=True)
class MCConfig:
    p: float = MC_P
    N: int = MC_N

    def __post_init__(self) -> None:
        check_dropout(self.p, "p")
        if not isinstance(self.N, (int, np.integer)) or self.N < 2:
            raise ValueError(f"N={self.N!r}: an unbiased variance needs at least 2 MC samples (N >= 2)")


def _as_tensor(images, device) -> torch.Tensor:
    if isinstance(images, np.ndarray):
        images = torch.from_numpy(images)
    x = images.to(device)
    if x.dtype == torch.uint8:
        x = x.float().div_(255.0)
    return x


@torch.no_grad()
def mc_samples(model: ResNet18Dropout, images, N: int, chunk: int = 4096, last_stage_only: bool = False) -> torch.Tensor:
    """(N, B) stochastic outputs, batched: the deterministic prefix once, the rest on an N*B stack.

    ``last_stage_only``: dropout only in the last stage and before the head (the first three
    stages' dropout layers off), so the deterministic prefix is most of the network.
    """
    dev = next(model.parameters()).device
    x = _as_tensor(images, dev)
    B = x.shape[0]
    prefix, rest = (model.features_prefix, model.from_prefix) if last_stage_only else (model.features_stem, model.from_stem)
    with mc_dropout(model):
        h = prefix(x)  # deterministic: once for all N passes
        stack = h.unsqueeze(0).expand(N, *h.shape).reshape(N * B, *h.shape[1:])
        out = torch.cat([rest(part) for part in torch.split(stack, chunk)])
    return out.reshape(N, B)


@torch.no_grad()
def mc_predict(model: ResNet18Dropout, images, cfg: MCConfig, batch_size: int = 256,
               last_stage_only: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Mean and unbiased variance of the N MC-dropout outputs for every image.

    The model's dropout rate and train/eval mode are the caller's again afterwards.
    """
    was_training = model.training
    try:
        with dropout_rate(model, cfg.p):
            if cfg.p == 0.0:  # every pass is the deterministic network: variance exactly 0
                dev = next(model.parameters()).device
                model.eval()
                mean = torch.cat([model(_as_tensor(images[i : i + batch_size], dev))[:, 0].cpu()
                                  for i in range(0, len(images), batch_size)]).numpy()
                return mean, np.zeros_like(mean)
            means, variances = [], []
            for start in range(0, len(images), batch_size):
                s = mc_samples(model, images[start : start + batch_size], cfg.N, last_stage_only=last_stage_only)
                means.append(s.mean(0).cpu())
                variances.append(s.var(0, correction=1).cpu())
            return torch.cat(means).numpy(), torch.cat(variances).numpy()
    finally:
        model.train(was_training)


@torch.no_grad()
def mc_predict_loop(model: ResNet18Dropout, images, cfg: MCConfig) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 1 as written: N separate stochastic forward passes."""
    dev = next(model.parameters()).device
    x = _as_tensor(images, dev)
    with dropout_rate(model, cfg.p), mc_dropout(model):
        outs = torch.stack([model(x)[:, 0] for _ in range(cfg.N)])
    return outs.mean(0).cpu().numpy(), outs.var(0, correction=1).cpu().numpy()


def nll_gaussian(y: np.ndarray, mean: np.ndarray, var: np.ndarray, floor: float = VARIANCE_FLOOR) -> np.ndarray:
    """The standard Gaussian NLL per sample: 0.5 log(2 pi s) + (y - m)^2 / (2 s)."""
    s = np.maximum(np.asarray(var, dtype=np.float64), floor)
    return 0.5 * np.log(2 * math.pi * s) + (np.asarray(y) - np.asarray(mean)) ** 2 / (2 * s)


def nll_paper(y: np.ndarray, mean: np.ndarray, var: np.ndarray, floor: float = VARIANCE_FLOOR) -> np.ndarray:
    """The paper's NLL as printed: -0.5 log(s) + (y - m)^2 / (2 s).

    It has a sign slip (the log term should be +0.5 log s); kept only to compare with
    the paper's Table I numbers.
    """
    s = np.maximum(np.asarray(var, dtype=np.float64), floor)
    return -0.5 * np.log(s) + (np.asarray(y) - np.asarray(mean)) ** 2 / (2 * s)


def metrics(y: np.ndarray, mean: np.ndarray, var: np.ndarray) -> dict[str, float]:
    """Table I's metrics over an evaluation set (MSE and L1 of the MC mean; both NLLs)."""
    err = np.asarray(y) - np.asarray(mean)
    return {
        "NLL_paper": float(nll_paper(y, mean, var).mean()),
        "NLL_gaussian": float(nll_gaussian(y, mean, var).mean()),
        "MSE": float(np.mean(err**2)),
        "L1": float(np.mean(np.abs(err))),
        "mean_variance": float(np.mean(var)),
        "corr_variance_sq_error": float(np.corrcoef(var, err**2)[0, 1]) if np.std(var) > 0 else float("nan"),
    }


class FastMC:
    """MC dropout of a network, the same estimator in fewer operations and other numerics.

    What differs from ``mc_samples`` (same architecture, same dropout layers, same p and N):

    * every BatchNorm folded into the convolution before it (``fold_batchnorm``);
    * everything before the first dropout layer -- the stem *and the first block* -- runs once per
      image (``mc_samples`` repeats the first block N times: the same numbers up to float rounding);
    * the dropout masks come from numpy's raw bits, all drawn before the passes (16 bits per decision:
      p rounded to a multiple of 2^-16, ``p_eff``; kept values times 1 / (1 - p_eff); torch's
      ``bernoulli_`` was a quarter of the MC forward here), from a generator seeded on every call by one
      draw from torch's current CPU stream -- so ``torch.manual_seed`` and a private stream (``uarl.rl.crn``) govern it
      exactly as they govern ``mc_samples``;
    * the convolutions in ``dtype`` (``bfloat16``: AMX / AVX512-bf16 on CPU, tensor cores on CUDA;
      ``float32`` keeps full precision) in channels-last layout; the pooled features, the head's
      dropout and the head in float32.

    Other numerics and other random numbers than ``mc_samples``: its g is another estimator's
    (``mc_dropout_fast``), validated beside ``mc_dropout`` in the risk-signal study, never swapped in.
    """

    DTYPES = ("bfloat16", "float32")

    def __init__(self, model: ResNet18Dropout, p: float, N: int, dtype: str = "bfloat16", compile: bool = False) -> None:
        """``compile``: the N passes after the shared prefix through ``torch.compile`` (inductor, weights frozen;
        ``compile_inference``): the same function up to rounding, compiled per input shape on first use."""
        from uarl.imitation.model import BasicBlock, compile_inference, inference_copy

        check_dropout(p, "p")
        if not isinstance(N, (int, np.integer)) or N < 2:
            raise ValueError(f"N={N!r}: an unbiased variance needs at least 2 MC samples (N >= 2)")
        if dtype not in self.DTYPES:
            raise ValueError(f"dtype={dtype!r}: allowed {list(self.DTYPES)}")
        self.p, self.N, self.dtype, self.compiled = float(p), int(N), getattr(torch, dtype), bool(compile)
        self._threshold = np.uint16(min(round(self.p * 2**self.MASK_BITS), 2**self.MASK_BITS - 1))
        self.p_eff = float(self._threshold) / 2**self.MASK_BITS
        """The drop probability the masks realise: p rounded to a multiple of 2^-16 (|p_eff - p| <= 7.7e-6)."""
        self.device = next(model.parameters()).device
        net = inference_copy(model, self.dtype)
        blocks = [m for m in net.body if isinstance(m, BasicBlock)]
        self.stem, self.first, self.blocks = net.stem, blocks[0], blocks[1:]
        self.head = copy.deepcopy(model.head).float().eval()
        self._shapes: dict[tuple, list[tuple[int, ...]]] = {}
        self._chain = compile_inference(self._passes) if compile else self._passes

    def _passes(self, h: torch.Tensor, masks: list[torch.Tensor], scale: float) -> torch.Tensor:
        """The N x B stack after the prefix: dropout (bool keep masks, times ``scale``) after every block; pooled, float32."""
        h = h * masks[0] * scale
        for block, mask in zip(self.blocks, masks[1:]):
            h = block(h) * mask * scale
        return torch.flatten(torch.nn.functional.adaptive_avg_pool2d(h, 1), 1).float()

    def _mask_shapes(self, h: torch.Tensor) -> list[tuple[int, ...]]:
        """(n, C, H, W) of every dropout layer's input after the prefix, for a stack of n = N x B."""
        key = tuple(h.shape)
        if key not in self._shapes:
            z, shapes = h[:1], [tuple(h.shape[1:])]
            for block in self.blocks:
                z = block(z)
                shapes.append(tuple(z.shape[1:]))
            self._shapes[key] = [(self.N * h.shape[0], *c) for c in shapes]
        return self._shapes[key]

    MASK_BITS = 16
    """Random bits per dropout decision: the drop probability is p rounded to a multiple of 2^-16 (``p_eff``)."""

    def _keep(self, rng: np.random.Generator, shape: tuple[int, ...]) -> torch.Tensor:
        """A Bernoulli(1 - p_eff) keep mask (bool) in ``shape``: 16 bits of numpy's raw generator output per
        element (four per 64-bit draw), kept where they are >= round(p * 2^16); drawn in (N, H, W, C) order
        for a 4-d shape (channels-last memory). Cheaper than ``Generator.random`` (0.75 against 2.4 ms for
        a 2-image call's 1.24 M decisions here), and a bool mask multiplies without a conversion pass."""
        n = int(np.prod(shape))
        bits = rng.bit_generator.random_raw((n + 3) // 4).view(np.uint16)[:n]
        keep = bits >= self._threshold
        if len(shape) == 4:
            b, c, h, w = shape
            return torch.from_numpy(keep.reshape(b, h, w, c)).permute(0, 3, 1, 2).to(self.device)
        return torch.from_numpy(keep.reshape(shape)).to(self.device)

    @torch.inference_mode()
    def samples(self, images) -> torch.Tensor:
        """(N, B) float32 stochastic outputs."""
        x = as_input(_as_tensor(images, self.device), self.dtype)
        B = x.shape[0]
        h = self.first(self.stem(x))  # deterministic: once per image
        stack = h.unsqueeze(0).expand(self.N, *h.shape).reshape(self.N * B, *h.shape[1:])
        stack = stack.contiguous(memory_format=torch.channels_last)
        rng = np.random.default_rng(int(torch.randint(0, 2**62, (1,)).item()))
        scale = 1.0 / (1.0 - self.p_eff)
        if self.p == 0.0:
            masks = [torch.ones(1, dtype=torch.bool, device=self.device)] * (1 + len(self.blocks))
            head_keep = torch.ones(1, dtype=torch.bool, device=self.device)
        else:
            masks = [self._keep(rng, shape) for shape in self._mask_shapes(h)]
            head_keep = self._keep(rng, (self.N * B, self.head.in_features))
        f = self._chain(stack, masks, scale)
        return self.head(f * head_keep * scale).reshape(self.N, B)

    def predict(self, images) -> tuple[np.ndarray, np.ndarray]:
        """Mean and unbiased variance of the N outputs for every image."""
        s = self.samples(images)
        return s.mean(0).cpu().numpy(), s.var(0, correction=1).cpu().numpy()
