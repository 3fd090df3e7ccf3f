"""The engine's numeric precision: fp32, or bf16 where the hardware makes it faster.

``auto`` picks bf16 on a CPU with AMX or AVX512-BF16 (bf16 matrix units make the networks
about 1.6x faster there, ``benchmarks/infer_speed.py``) and on a CUDA GPU that supports it,
fp32 elsewhere; the environment variable ``SAVO_PRECISION=fp32|bf16`` overrides ``auto``.
"""

from __future__ import annotations

from typing import Literal, get_args

import torch

from savo.errors import ArgumentError
from savo.utils.precision import bf16_is_fast

__all__ = ["Precision", "PRECISIONS", "choose_precision"]

#: Accepted ``precision`` values (the Literal type, and the tuple of its values).
Precision = Literal["auto", "fp32", "bf16"]
PRECISIONS: tuple[Precision, ...] = get_args(Precision)


def choose_precision(requested: Precision, device: torch.device) -> tuple[Literal["fp32", "bf16"], str]:
    """(``fp32`` or ``bf16``, the reason) for ``requested`` in :data:`PRECISIONS` on ``device``."""
    if requested not in PRECISIONS:
        raise ArgumentError(f"precision must be one of {', '.join(PRECISIONS)}, got {requested!r}")
    if requested != "auto":
        return requested, "requested"
    fast, why = bf16_is_fast(device)
    return ("bf16" if fast else "fp32"), f"auto: {why}"
