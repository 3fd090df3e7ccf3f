"""Structural similarity (Wang et al. 2004) with a box window, as a per-pixel map.

The local means, variances and covariance are box averages (``avg_pool2d`` with stride 1)
over a ``window`` x ``window`` neighbourhood; the paper uses a 10x10 window. The input
is reflect-padded by ``(window-1)//2`` before and ``window//2`` after each axis
(4 and 5 for a window of 10) so that the map has the input's size even for even windows,
and border pixels see mirrored content rather than zeros.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from savo.utils.shapes import check_shape

__all__ = ["ssim", "SSIM_C1", "SSIM_C2"]

#: Stabilising constants (K1 L)^2 and (K2 L)^2 for images in [0, 1].
SSIM_C1 = 0.01**2
SSIM_C2 = 0.03**2


def ssim(x: torch.Tensor, y: torch.Tensor, window: int = 10, c1: float = SSIM_C1, c2: float = SSIM_C2) -> torch.Tensor:
    """Per-pixel SSIM of two image batches.

    Args:
        x, y: (B, C, H, W) images in [0, 1], H and W larger than ``window // 2``.
        window: side of the square box window (>= 1).
    Returns:
        (B, C, H, W) SSIM in [-1, 1]; 1 where x and y agree locally.
    """
    dims = check_shape("x", x, ("B", "C", "H", "W"), "ssim")
    check_shape("y", y, ("B", "C", "H", "W"), "ssim", dims, context=" (the same shape as x)")
    if window < 1:
        raise ValueError(f"ssim: window must be at least 1, got {window}")
    if min(x.shape[-2:]) <= window // 2:
        raise ValueError(f"ssim: images {tuple(x.shape[-2:])} are too small for a {window}x{window} window")
    # Statistics in float32: under fp16 autocast the variances lose too many digits.
    x, y = x.float(), y.float()
    before, after = (window - 1) // 2, window // 2
    pad = (before, after, before, after)

    # The five local means in one call, the box filter as two 1-D depthwise convolutions
    # (columns, then rows): the same averages as a window x window avg_pool2d, 6x faster
    # forward and backward on the CPU (the 2-D pool was a third of a CPU training step).
    # Autocast off: in bf16, E[x^2] - E[x]^2 would cancel to noise.
    c = x.shape[1]
    stacked = torch.cat([x, y, x * x, y * y, x * y], 1)
    if window > 1:
        n = stacked.shape[1]
        box = torch.full((n, 1, window, 1), 1.0 / window, dtype=stacked.dtype, device=stacked.device)
        with torch.autocast(device_type=stacked.device.type, enabled=False):
            stacked = F.pad(stacked, pad, mode="reflect")
            stacked = F.conv2d(F.conv2d(stacked, box, groups=n), box.transpose(2, 3), groups=n)
    mu_x, mu_y, mean_xx, mean_yy, mean_xy = stacked.split(c, 1)
    var_x = mean_xx - mu_x * mu_x
    var_y = mean_yy - mu_y * mu_y
    cov = mean_xy - mu_x * mu_y
    numerator = (2 * mu_x * mu_y + c1) * (2 * cov + c2)
    denominator = (mu_x * mu_x + mu_y * mu_y + c1) * (var_x + var_y + c2)
    return (numerator / denominator).clamp(-1.0, 1.0)
