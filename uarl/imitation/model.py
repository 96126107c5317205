"""The IL network: ResNet18 with a dropout layer after each convolutional block.

Written in plain torch: torchvision's wheel from the registry does not import beside the
pinned CPU build of torch 2.13.0 (``operator torchvision::nms does not exist``), and
all we need of it is the ResNet18 layout (BasicBlock stages [2, 2, 2, 2], widths
64-128-256-512, the 7x7/2 stem and 3x3/2 max-pool).

Where the dropout layers are (the paper: "a dropout layer after each convolutional
block"): after each of the 8 residual BasicBlocks, on the block's output (after the
residual addition and ReLU), plus one before the regression head. Element-wise dropout
(``F.dropout``) as in Gal & Ghahramani's MC dropout. The stem (conv-BN-ReLU-maxpool) has
none, so it is deterministic and ``features_stem`` can run once for all N MC passes.
Dropout placed *inside* a block (between its two convolutions) would also be "after a
convolution", but would leave the skip path un-dropped; after the block every path is.

The dropout rate is an attribute (``set_dropout``) so a trained network can be evaluated
with another rate, as in the paper's Table I.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from typing import Iterator

import torch
import torch.nn.functional as F
from torch import nn

from uarl import paths


class MCDropout(nn.Module):
    """Element-wise dropout whose rate can change after training.

    Active in training mode, and in evaluation mode too while ``mc`` is True (MC dropout
    with BatchNorm in inference mode).
    """

    def __init__(self, p: float) -> None:
        super().__init__()
        self.p = float(p)
        self.mc = False

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.p == 0.0 or not (self.training or self.mc):
            return x
        return F.dropout(x, self.p, training=True)

    def extra_repr(self) -> str:
        return f"p={self.p}"


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = None
        if stride != 1 or inplanes != planes:
            self.downsample = nn.Sequential(nn.Conv2d(inplanes, planes, 1, stride, bias=False), nn.BatchNorm2d(planes))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = F.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return F.relu(out + identity)


class ResNet18Dropout(nn.Module):
    """ResNet18 + dropout after every BasicBlock; regresses one steering value.

    Input: float images in [0, 1], shape (B, in_channels, H, W). Output: (B, 1).
    """

    def __init__(self, dropout: float = 0.3, in_channels: int = 3, image_size: int = 64, width: int = 64) -> None:
        super().__init__()
        check_dropout(dropout, "dropout")
        self.in_channels, self.image_size, self.width = in_channels, image_size, width
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, width, 7, 2, 3, bias=False),
            nn.BatchNorm2d(width),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, 2, 1),
        )
        layers: list[nn.Module] = []
        inplanes = width
        for i, planes in enumerate((width, 2 * width, 4 * width, 8 * width)):
            for j in range(2):
                stride = 2 if (i > 0 and j == 0) else 1
                layers += [BasicBlock(inplanes, planes, stride), MCDropout(dropout)]
                inplanes = planes
        self.body = nn.Sequential(*layers)
        self.head_dropout = MCDropout(dropout)
        self.head = nn.Linear(inplanes, 1)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        for m in self.modules():  # zero-init the last BN of each block (standard ResNet trick)
            if isinstance(m, BasicBlock):
                nn.init.zeros_(m.bn2.weight)

    @property
    def dropout(self) -> float:
        return next(m.p for m in self.modules() if isinstance(m, MCDropout))

    def set_dropout(self, p: float) -> "ResNet18Dropout":
        check_dropout(p, "p")
        for m in self.modules():
            if isinstance(m, MCDropout):
                m.p = float(p)
        return self

    LAST_STAGE = 12
    """Index in ``body`` where the last stage (two BasicBlocks + their dropouts) starts."""

    def features_stem(self, x: torch.Tensor) -> torch.Tensor:
        """The deterministic part before the first dropout layer."""
        return self.stem(x)

    def from_stem(self, h: torch.Tensor) -> torch.Tensor:
        return self.from_body(self.body(h))

    def from_body(self, h: torch.Tensor) -> torch.Tensor:
        h = torch.flatten(F.adaptive_avg_pool2d(h, 1), 1)
        return self.head(self.head_dropout(h))

    def features_prefix(self, x: torch.Tensor) -> torch.Tensor:
        """Stem and the first three stages with their dropout layers off (deterministic)."""
        h = self.stem(x)
        for m in self.body[: self.LAST_STAGE]:
            if not isinstance(m, MCDropout):
                h = m(h)
        return h

    def from_prefix(self, h: torch.Tensor) -> torch.Tensor:
        """The last stage and the head, dropout as the mode says."""
        return self.from_body(self.body[self.LAST_STAGE :](h))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.from_stem(self.features_stem(x))


def fold_batchnorm(model: "ResNet18Dropout") -> "ResNet18Dropout":
    """An eval-mode copy with every BatchNorm folded into the convolution before it
    (``torch.nn.utils.fusion.fuse_conv_bn_eval``): the same function in eval mode up to float
    rounding, fewer passes over the activations. For inference only (MC dropout keeps working:
    the dropout layers sit after the blocks)."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    out = copy.deepcopy(model).eval()
    out.stem[0] = fuse_conv_bn_eval(out.stem[0], out.stem[1])
    out.stem[1] = nn.Identity()
    for m in out.modules():
        if isinstance(m, BasicBlock):
            m.conv1, m.bn1 = fuse_conv_bn_eval(m.conv1, m.bn1), nn.Identity()
            m.conv2, m.bn2 = fuse_conv_bn_eval(m.conv2, m.bn2), nn.Identity()
            if isinstance(getattr(m, "downsample", None), nn.Sequential) and len(m.downsample) == 2:
                m.downsample = nn.Sequential(fuse_conv_bn_eval(m.downsample[0], m.downsample[1]))
    return out


def inference_copy(model: nn.Module, dtype: "torch.dtype | None" = None) -> nn.Module:
    """``model`` ready for inference: eval mode, no gradients. With ``dtype``: a copy with every BatchNorm
    folded into its convolution (``fold_batchnorm``), cast to ``dtype`` and channels-last -- other numerics,
    the form ``ILFeatures`` (``algo.encoder_dtype``) and ``FastMC`` run; feed it ``as_input(x, dtype)``.
    Without: the same module, frozen in place (its numerics unchanged)."""
    if dtype is not None:
        model = fold_batchnorm(model).to(dtype).to(memory_format=torch.channels_last)
    model.eval()
    for q in model.parameters():
        q.requires_grad_(False)
    return model


def as_input(x: torch.Tensor, dtype: "torch.dtype | None" = None) -> torch.Tensor:
    """A batch for an ``inference_copy(model, dtype)``: cast to ``dtype`` and channels-last (unchanged without)."""
    return x if dtype is None else x.to(dtype).contiguous(memory_format=torch.channels_last)


COMPILE_OFF = "algo.encoder_compile: false for the RL encoder, compile: false in an estimator's params"


def cpp_compiler() -> str | None:
    """The C++ compiler inductor would use on CPU (``$CXX``, else g++, c++ or clang++ on the PATH), or None."""
    for name in filter(None, (os.environ.get("CXX"), "g++", "c++", "clang++")):
        if shutil.which(name):
            return name
    return None


def require_compiler(what: str) -> None:
    """Fail in one line, before any work, where ``what`` asks for compiled CPU code and no C++ compiler is here."""
    if cpp_compiler() is None:
        raise RuntimeError(f"{what}: torch.compile (inductor) needs a C++ compiler on CPU and none was found ($CXX, g++, "
                           f"c++, clang++); allowed: install one, or run eager ({COMPILE_OFF})")


def inductor_cache_in_build() -> str:
    """Where inductor keeps its compiled kernels: ``$TORCHINDUCTOR_CACHE_DIR`` if the user set it, else
    ``<build>/torchinductor`` (set here: inductor's default is the system's temporary folder, and training writes
    nothing outside the build folder). Returns the folder."""
    now = os.environ.get("TORCHINDUCTOR_CACHE_DIR")
    # unset, or inductor's own default (``<tmp>/torchinductor_<user>``, which importing inductor sets: not asked for
    # torch._inductor's own function, whose import makes that folder)
    if now is None or (os.path.dirname(os.path.abspath(now)) == os.path.abspath(tempfile.gettempdir())
                       and os.path.basename(now).startswith("torchinductor_")):
        os.environ["TORCHINDUCTOR_CACHE_DIR"] = str(paths.BUILD / "torchinductor")  # read when called: tests move it
    return os.environ["TORCHINDUCTOR_CACHE_DIR"]


def compile_inference(fn, backend: str = "inductor"):
    """``torch.compile(fn)`` for inference (inductor with frozen weights), compiled afresh for its caller and
    never silently eager.

    dynamo keeps its compiled entries on the function's code object and guards each on the weights it
    read: every run of a worker process builds its own networks, so with one shared code object the
    9th network of a process would pass dynamo's recompile limit and run eager -- other numerics,
    without an error. Each call here compiles a copy of ``fn`` with a code object of its own, and
    hitting the limit anyway (a ninth input shape) raises instead of falling back. The callable returned
    runs it under inductor's ``freezing`` (weights as constants: compiled on first use, so every
    compilation sees it); ``.compiled`` is the ``torch.compile`` object."""
    cache = inductor_cache_in_build()  # before inductor's config is imported: it creates its default folder when it is
    import torch._dynamo.config as dynamo
    import torch._inductor.codecache as codecache
    import torch._inductor.config as inductor

    # inductor's precompiled headers go to its default folder whatever the cache's (a path fixed at its import)
    codecache._HEADER_DIR = os.path.join(cache, "precompiled_headers")
    codecache._HEADER_LOCK_DIR = os.path.join(codecache._HEADER_DIR, "locks")

    if backend == "inductor" and not torch.cuda.is_available():
        require_compiler("compiled inference")
    dynamo.fail_on_recompile_limit_hit = True
    bound = getattr(fn, "__self__", None)
    f = getattr(fn, "__func__", fn)
    fresh = types.FunctionType(f.__code__.replace(), f.__globals__, f.__name__, f.__defaults__, f.__closure__)
    compiled = torch.compile(types.MethodType(fresh, bound) if bound is not None else fresh, dynamic=False, backend=backend)

    @functools.wraps(fn)
    def run(*args, **kwargs):
        with inductor.patch(freezing=True):
            return compiled(*args, **kwargs)

    run.compiled = compiled
    return run


def check_dropout(p: float, name: str = "p") -> float:
    if not (0.0 <= float(p) < 1.0):
        raise ValueError(f"{name}={p!r}: dropout probability must be in [0, 1)")
    return float(p)


@contextlib.contextmanager
def dropout_rate(model: "ResNet18Dropout", p: float) -> Iterator["ResNet18Dropout"]:
    """Temporarily another dropout rate (the caller's rate is restored afterwards)."""
    before = model.dropout
    model.set_dropout(p)
    try:
        yield model
    finally:
        model.set_dropout(before)


@contextlib.contextmanager
def mc_dropout(model: nn.Module) -> Iterator[nn.Module]:
    """Evaluation mode (BatchNorm uses running statistics) with dropout active."""
    was_training = model.training
    model.eval()
    drops = [m for m in model.modules() if isinstance(m, MCDropout)]
    for m in drops:
        m.mc = True
    try:
        yield model
    finally:
        for m in drops:
            m.mc = False
        model.train(was_training)


import copy
import functools
import os
import shutil
import types

from uarl.plumbing import device  # noqa: E402,F401 - where torch computes (uarl.plumbing)
