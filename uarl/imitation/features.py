"""The frozen IL network as a feature encoder (``algo.encoder: il_features``; ``uarl.encoders``): uint8 camera
frames -> the imitation network's pooled last-stage activations (member 0 of 02_imitation, eval mode, dropout
off), what its ``head`` reads. It lives with the IL network (``uarl.imitation.model``), below the risk
estimators and the RL agent that both read it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uarl.plumbing import device as pick


class ILFeatures:
    """uint8 images (B, C, H, W) -> float32 features (B, dim) of the frozen IL network."""

    DTYPES = ("float32", "bfloat16")

    @classmethod
    def of(cls, spec) -> "ILFeatures":
        """A run's (``uarl.encoders``: ``il_features``): its IL networks, device, compilation and precision."""
        a = spec.study.algo
        return cls(spec.input_dirs["imitation"], device=spec.study.run.device, compile=a.encoder_compile, dtype=a.encoder_dtype)

    def __init__(self, il_dir: str | Path, device: str = "auto", member: int = 0, compile: bool = False,
                 dtype: str = "float32") -> None:
        """``compile``: run the features through ``torch.compile`` (inductor with frozen weights;
        ``algo.encoder_compile``): the same function up to float rounding, compiled on first use of a batch size.
        ``dtype`` (``algo.encoder_dtype``): ``bfloat16`` runs the network with every BatchNorm folded into its
        convolution, in bf16 and channels-last (other numerics: features within ~0.5% of float32's)."""
        import torch

        from uarl.imitation.model import as_input, compile_inference, inference_copy
        from uarl.imitation.train import load_member

        if dtype not in self.DTYPES:
            raise ValueError(f"dtype={dtype!r}: allowed {list(self.DTYPES)} (algo.encoder_dtype)")
        self.device = pick(device)
        self.dtype = getattr(torch, dtype)
        self._cast = None if dtype == "float32" else self.dtype  # float32: the network as trained, unfolded
        self.model = inference_copy(load_member(il_dir, member, device=self.device)[0], self._cast)
        self.dim = int(self.model.head.in_features)
        self._torch, self._as_input = torch, as_input
        self.compiled = bool(compile)
        self._fn = compile_inference(self._features) if compile else self._features

    def _features(self, x):
        m = self.model
        h = m.body(m.stem(x))
        return self._torch.flatten(self._torch.nn.functional.adaptive_avg_pool2d(h, 1), 1)

    def _input(self, images: np.ndarray):
        x = self._torch.from_numpy(np.ascontiguousarray(images)).to(self.device).float().div_(255.0)
        return self._as_input(x, self._cast)

    def __call__(self, images: np.ndarray) -> np.ndarray:
        torch = self._torch
        self.model.eval()  # dropout layers are identities in eval mode (mc is False)
        with torch.inference_mode():
            return self._fn(self._input(images)).float().cpu().numpy()

    def pooled(self, images: np.ndarray, grid: int) -> np.ndarray:
        """The last-stage activations average-pooled to ``grid`` x ``grid`` (eager; ``grid`` 1: the features
        up to rounding), flattened channel-major: (B, dim * grid * grid). For probes (``uarl.procedures.probe``)."""
        torch, m = self._torch, self.model
        m.eval()
        with torch.inference_mode():
            h = torch.nn.functional.adaptive_avg_pool2d(m.body(m.stem(self._input(images))), grid)
            return torch.flatten(h, 1).float().cpu().numpy()
