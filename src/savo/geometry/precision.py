"""Geometry runs in float32 whatever the caller's autocast.

Under bf16 autocast ``torch.matmul`` runs in bf16, whose 8-bit mantissa puts a projected
pixel coordinate between 128 and 256 on a 1-pixel grid: a warp then cannot see the
sub-pixel motions that the photometric loss learns from (bf16 training collapsed the depth
that way; docs/deviations.md). :func:`full_precision` turns autocast off inside a geometry
function and promotes its half-precision tensor arguments to float32.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, TypeVar

import torch

__all__ = ["full_precision"]

F = TypeVar("F", bound=Callable[..., Any])
_HALF = (torch.bfloat16, torch.float16)


def _promote(x: Any) -> Any:
    return x.float() if isinstance(x, torch.Tensor) and x.dtype in _HALF else x


def full_precision(fn: F) -> F:
    """Decorator: ``fn`` runs with autocast off, half-precision tensor arguments as float32.

    >>> @full_precision
    ... def product(a, b):
    ...     return a @ b
    >>> with torch.autocast("cpu", dtype=torch.bfloat16):
    ...     product(torch.ones(2, 2), torch.ones(2, 2)).dtype
    torch.float32
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        device = next((a.device.type for a in (*args, *kwargs.values()) if isinstance(a, torch.Tensor)), "cpu")
        with torch.autocast(device_type=device, enabled=False):
            return fn(*map(_promote, args), **{k: _promote(v) for k, v in kwargs.items()})

    return wrapper  # type: ignore[return-value]
