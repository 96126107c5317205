"""Monte-Carlo dropout (the paper's Algorithm 1) and the metrics of Table I.

``mc_predict`` runs the N stochastic passes of a batch of images as one forward: the
deterministic stem runs once, its output is repeated N times along the batch, and the
rest of the network (every dropout layer active, BatchNorm in inference mode) runs on the
N x B stack. It returns the mean and the **unbiased** variance (correction 1, the
paper's appendix) of the N outputs. ``mc_predict_loop`` is Algorithm 1 as written: N
separate forward passes; both estimate the same distribution (tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from uarl.imitation.model import ResNet18Dropout, check_dropout, dropout_rate, mc_dropout

VARIANCE_FLOOR = 1e-6
"""Variances are clamped to at least this before the log in the NLLs (a zero variance,
e.g. with p = 0, would give an infinite NLL). Same role as GaussianNLLLoss's ``eps``."""

PAPER_CONFIGS = ((0.2, 10), (0.3, 20), (0.4, 20))
"""The (p, N) configurations of the paper's Table I."""


@dataclass(frozen=True)
class MCConfig:
    p: float = 0.3
    N: int = 20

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
