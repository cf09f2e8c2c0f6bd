"""Which precision the batched engine's matmuls run in, and why.

``bf16`` runs the layers' matmuls in bfloat16 (``torch.autocast``) with fp32 master
weights, optimizer state and losses. It pays only where the CPU multiplies bf16 natively
(AVX512-BF16 or AMX); elsewhere oneDNN emulates it, slower than fp32, so the engine falls
back to fp32, says so on stderr and records the applied precision in ``config.json``.
A CUDA device always has bf16 autocast.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path

import torch

__all__ = ["PRECISIONS", "cpu_has_bf16", "resolve_precision", "autocast"]

PRECISIONS = ("fp32", "bf16")
_BF16_FLAGS = ("avx512_bf16", "amx_bf16")


def cpu_has_bf16(cpuinfo: str | Path = "/proc/cpuinfo") -> bool:
    """Whether the CPU multiplies bf16 natively (its flags name AVX512-BF16 or AMX-BF16)."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:  # not Linux: ask oneDNN instead
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    flags = next((line for line in text.splitlines() if line.startswith("flags")), "")
    return any(flag in flags.split() for flag in _BF16_FLAGS)


def resolve_precision(requested: str, device: torch.device, has_bf16: bool | None = None) -> str:
    """The precision the engine applies: ``requested``, or fp32 where bf16 would be emulated.

    Args:
        requested: ``"fp32"`` or ``"bf16"``.
        device: where the nets live.
        has_bf16: the CPU check's answer (default: :func:`cpu_has_bf16`); for tests.
    """
    if requested == "fp32" or device.type == "cuda":
        return requested
    if has_bf16 is None:
        has_bf16 = cpu_has_bf16()
    if not has_bf16:
        print(
            "confounded_envs.benchmark: warning: this CPU has no native bf16 (AVX512-BF16 "
            "or AMX); --precision bf16 runs in fp32 (config.json: precision_applied)",
            file=sys.stderr,
        )
        return "fp32"
    return "bf16"


@contextlib.contextmanager
def autocast(precision: str, device: torch.device) -> Iterator[None]:
    """The matmuls of the block in ``precision`` (a no-op for fp32)."""
    if precision == "bf16":
        with torch.autocast(device.type, dtype=torch.bfloat16):
            yield
    else:
        yield
