"""Structural similarity (Wang et al. 2004) with a box window, as a per-pixel map.

The local means, variances and covariance are box averages (stride 1) over a
``window`` x ``window`` neighbourhood; the paper uses a 10x10 window. The input is
reflect-padded by ``(window-1)//2`` before and ``window//2`` after each axis (4 and 5 for
a window of 10) so that the map has the input's size even for even windows, and border
pixels see mirrored content rather than zeros.

:func:`ssim_many` compares several images with one target (the appearance loss's warps
at every scale against the same target frame): the target's local statistics are
computed once, and every comparison is one batched call.

On constant images the contrast and structure terms are 1 and SSIM is the luminance term
``(2 a b + C1) / (a^2 + b^2 + C1)``: 0.8001 for 0.5 against 0.25, 1 for equal images:

>>> import torch
>>> a, b = torch.full((1, 1, 12, 12), 0.5), torch.full((1, 1, 12, 12), 0.25)
>>> round(ssim(a, b)[0, 0, 6, 6].item(), 4), round((2 * 0.5 * 0.25 + SSIM_C1) / (0.25 + 0.0625 + SSIM_C1), 4)
(0.8001, 0.8001)
>>> noise = torch.rand(1, 1, 12, 12, generator=torch.Generator().manual_seed(0))
>>> bool(torch.allclose(ssim(noise, noise), torch.ones(()), atol=1e-5))
True
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from savo.utils.shapes import check_shape

__all__ = ["ssim", "ssim_many", "SSIM_C1", "SSIM_C2"]

#: Stabilising constants (K1 L)^2 and (K2 L)^2 for images in [0, 1].
SSIM_C1 = 0.01**2
SSIM_C2 = 0.03**2


def _box_mean(x: torch.Tensor, window: int) -> torch.Tensor:
    """(N, C, H, W) float32 -> (N, C, H, W) reflect-padded ``window`` x ``window`` box means."""
    if window == 1:
        return x
    before, after = (window - 1) // 2, window // 2
    n = x.shape[1]
    # The box filter as two 1-D depthwise convolutions (columns, then rows): the same averages
    # as a window x window avg_pool2d, 6x faster than it in NCHW memory and 3x faster again in
    # channels-last (forward and backward, on the CPU). The result goes back to NCHW: mixed
    # layouts make the element-wise SSIM that follows 3x slower.
    # Autocast off: in bf16, E[x^2] - E[x]^2 would cancel to noise.
    box = torch.full((n, 1, window, 1), 1.0 / window, dtype=x.dtype, device=x.device)
    with torch.autocast(device_type=x.device.type, enabled=False):
        padded = F.pad(x, (before, after, before, after), mode="reflect").contiguous(memory_format=torch.channels_last)
        return F.conv2d(F.conv2d(padded, box, groups=n), box.transpose(2, 3), groups=n).contiguous()


def _check_window(name: str, x: torch.Tensor, window: int) -> None:
    if window < 1:
        raise ValueError(f"{name}: window must be at least 1, got {window}")
    if min(x.shape[-2:]) <= window // 2:
        raise ValueError(f"{name}: images {tuple(x.shape[-2:])} are too small for a {window}x{window} window")


def ssim_many(
    xs: list[torch.Tensor], y: torch.Tensor, window: int = 10, c1: float = SSIM_C1, c2: float = SSIM_C2
) -> list[torch.Tensor]:
    """Per-pixel SSIM of each of several image batches against the same target batch.

    Args:
        xs: K tensors (B, C, H, W), images in [0, 1].
        y: (B, C, H, W) the target images, H and W larger than ``window // 2``.
        window: side of the square box window (>= 1).
    Returns:
        K maps (B, C, H, W), ``ssim(xs[k], y)`` each, in [-1, 1].
    """
    dims = check_shape("y", y, ("B", "C", "H", "W"), "ssim_many")
    if not xs:
        raise ValueError("ssim_many: no images to compare")
    for k, x in enumerate(xs):
        check_shape(f"xs[{k}]", x, ("B", "C", "H", "W"), "ssim_many", dims, context=" (the target's shape)")
    _check_window("ssim_many", y, window)
    # Statistics in float32: under fp16 autocast the variances lose too many digits.
    y = y.float()
    k, c = len(xs), y.shape[1]
    mu_y, mean_yy = _box_mean(torch.cat([y, y * y], 1), window).split(c, 1)
    var_y_c2 = mean_yy - mu_y * mu_y + c2
    mu_yy_c1 = mu_y * mu_y + c1
    # The K images as a leading axis that broadcasts against the target's (B, C, H, W) terms.
    x = torch.stack([t.float() for t in xs])  # (K, B, C, H, W)
    stats = _box_mean(torch.cat([x, x * x, x * y], 2).flatten(0, 1), window)
    mu_x, mean_xx, mean_xy = stats.unflatten(0, (k, y.shape[0])).split(c, 2)
    var_x = mean_xx - mu_x * mu_x
    cov = mean_xy - mu_x * mu_y
    numerator = (2 * mu_x * mu_y + c1) * (2 * cov + c2)
    denominator = (mu_x * mu_x + mu_yy_c1) * (var_x + var_y_c2)
    return list((numerator / denominator).clamp(-1.0, 1.0).unbind(0))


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
    _check_window("ssim", x, window)
    return ssim_many([x], y, window, c1, c2)[0]
