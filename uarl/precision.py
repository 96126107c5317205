"""A network's precision as parameters give it (``auto``, ``bfloat16``, ``float32``), resolved for this machine.

Torch-free where it can be: the configuration resolves ``auto`` when parameters are validated, and the
analysis validates parameters without loading torch (``tests/test_layout.py``). The CPU criterion is
oneDNN's own for bf16 kernels (torch's ``mkldnn_bf16_device_check``: AVX512 BW, VL and DQ on x86, BF16 on
ARM), read from ``/proc/cpuinfo``; a test checks it against ``torch.ops.mkldnn._is_mkldnn_bf16_supported``.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

DTYPE_CHOICES = ("auto", "bfloat16", "float32")
"""A network's precision as parameters give it: ``auto`` is this machine's (``resolve_dtype``)."""


@functools.lru_cache(maxsize=1)
def cpu_bf16() -> bool:
    """Whether this CPU has oneDNN's bf16 kernels (x86: AVX512 BW + VL + DQ, e.g. Intel Xeon with AMX; ARM: BF16)."""
    flags: set[str] = set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key = line.split(":", 1)[0].strip().lower()
            if key in ("flags", "features"):
                flags = set(line.split(":", 1)[1].split())
                break
    except OSError:
        return False
    return {"avx512bw", "avx512vl", "avx512dq"} <= flags or "bf16" in flags


def cuda_available() -> bool:
    """``torch.cuda.is_available()``, without loading torch where no NVIDIA driver is loaded."""
    if "torch" not in sys.modules and not Path("/proc/driver/nvidia/version").exists():
        return False
    import torch

    return bool(torch.cuda.is_available())


def native_bf16(prefer: str = "auto") -> bool:
    """Whether the device ``prefer`` names ("auto": CUDA when present, else the CPU) runs bf16 convolutions
    natively: CUDA with bf16 support, or a CPU with oneDNN's bf16 kernels (``cpu_bf16``). Measured (one thread,
    ``FastMC`` batch 2, N 20): Intel Xeon with AMX-bf16 bf16 ~2x faster than float32; AMD EPYC with AVX2 only
    bf16 6.2x slower (394 against 64 ms per call)."""
    if prefer == "cuda" or (prefer == "auto" and cuda_available()):
        import torch

        return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
    return cpu_bf16()


def resolve_dtype(dtype: str, prefer: str = "auto") -> str:
    """``dtype`` as a run computes it: ``auto`` -> ``bfloat16`` where the device has bf16 units
    (``native_bf16``), else ``float32``; ``bfloat16`` and ``float32`` as given. Resolved when parameters are
    validated, so the precision a run computes in is the one its identity names (another machine kind,
    another precision: other runs, other keys)."""
    if dtype not in DTYPE_CHOICES:
        raise ValueError(f"dtype={dtype!r}: allowed {list(DTYPE_CHOICES)}")
    if dtype != "auto":
        return dtype
    return "bfloat16" if native_bf16(prefer) else "float32"
