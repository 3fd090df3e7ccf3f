"""Whether a device runs bf16 faster than fp32: the one test behind ``train.amp=auto`` and
``--precision auto``.

A CPU does only with bf16 matrix units: AMX or AVX512-BF16 (measured on this project's
reference CPU: bf16 matmul about 1.8 TFLOP/s against 290 GFLOP/s in fp32); without them
PyTorch emulates bf16 and it is slower than fp32. A CUDA GPU does when it supports bf16.
``SAVO_PRECISION=fp32|bf16`` in the environment overrides the test (for a CPU whose flags
mislead, or to compare the two paths).
"""

from __future__ import annotations

import os

import torch

__all__ = ["bf16_is_fast"]


def bf16_is_fast(device: torch.device) -> tuple[bool, str]:
    """(whether ``device`` should run bf16 autocast, the reason in words)."""
    forced = os.environ.get("SAVO_PRECISION", "").strip().lower()
    if forced in ("fp32", "bf16"):
        return forced == "bf16", f"SAVO_PRECISION={forced}"
    if device.type == "cuda":
        if torch.cuda.is_bf16_supported():
            return True, "this CUDA GPU supports bf16"
        return False, "this CUDA GPU has no bf16"
    if device.type == "cpu":
        cpu = torch.cpu
        amx = getattr(cpu, "_is_amx_tile_supported", lambda: False)()
        avx_bf16 = getattr(cpu, "_is_avx512_bf16_supported", lambda: False)()
        if amx or avx_bf16:
            return True, f"this CPU has {'AMX' if amx else 'AVX512-BF16'}"
        return False, "this CPU has no bf16 matrix units (AMX / AVX512-BF16), fp32 is faster there"
    return False, f"fp32 on {device.type}"
