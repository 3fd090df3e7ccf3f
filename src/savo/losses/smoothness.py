"""Edge-aware depth smoothness of Sec. 3.6:
L_smo = mean |d_x D| exp(-|d_x I|) + |d_y D| exp(-|d_y I|).

``D`` is the disparity divided by its per-image mean (monodepth2): the paper writes the
depth, but on raw depth (or raw disparity) the loss can be lowered just by shrinking the
global scale, which monocular training does not constrain. With
``loss.smooth_on_disparity=false`` the same mean-normalised form is applied to depth,
closer to the paper's equation. Image gradients are the channel-mean absolute
differences. Scales are weighted 1/2^s and summed (SfMLearner).

A constant disparity costs nothing; a ramp costs the same at any global scale (the mean
normalisation), and less across an image edge than on a flat image:

>>> import torch
>>> ramp = torch.linspace(1.0, 2.0, 8).repeat(8, 1).view(1, 1, 8, 8)
>>> flat, edges = torch.zeros(1, 3, 8, 8), torch.arange(8.0).repeat(8, 1).expand(1, 3, 8, 8)
>>> edge_aware_smoothness(torch.ones(1, 1, 8, 8), flat).item()
0.0
>>> a, b = edge_aware_smoothness(ramp, flat), edge_aware_smoothness(10 * ramp, flat)
>>> round(a.item(), 6) == round(b.item(), 6), round(a.item(), 4)
(True, 0.0952)
>>> bool(edge_aware_smoothness(ramp, edges) < a)
True
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from savo.utils.shapes import check_shape

__all__ = ["edge_aware_smoothness", "multiscale_smoothness"]


def edge_aware_smoothness(disp: torch.Tensor, image: torch.Tensor, normalise: bool = True) -> torch.Tensor:
    """disp (N, 1, h, w), image (N, 3, h, w) -> scalar mean edge-aware gradient penalty."""
    dims = check_shape("disp", disp, ("N", 1, "h", "w"), "edge_aware_smoothness")
    check_shape("image", image, ("N", "C", "h", "w"), "edge_aware_smoothness", dims, context=" like disp")
    d = disp.float()
    if normalise:
        d = d / d.mean(dim=(2, 3), keepdim=True).clamp_min(1e-7)
    img = image.float()
    dx_d = (d[..., :, 1:] - d[..., :, :-1]).abs()
    dy_d = (d[..., 1:, :] - d[..., :-1, :]).abs()
    dx_i = (img[..., :, 1:] - img[..., :, :-1]).abs().mean(1, keepdim=True)
    dy_i = (img[..., 1:, :] - img[..., :-1, :]).abs().mean(1, keepdim=True)
    return (dx_d * torch.exp(-dx_i)).mean() + (dy_d * torch.exp(-dy_i)).mean()


def multiscale_smoothness(maps: list[torch.Tensor], image: torch.Tensor, normalise: bool = True) -> torch.Tensor:
    """Sum over scales s of smoothness(maps[s], image resized to its size) / 2^s.

    maps: per scale, (N, 1, h_s, w_s) disparity (or depth); image: (N, 3, H, W).
    """
    if not maps:
        raise ValueError("multiscale_smoothness: no maps given")
    total = image.new_zeros((), dtype=torch.float32)
    for s, m in enumerate(maps):
        img = image if tuple(m.shape[-2:]) == tuple(image.shape[-2:]) else F.interpolate(image.float(), size=tuple(m.shape[-2:]), mode="area")
        total = total + edge_aware_smoothness(m, img, normalise) / (2**s)
    return total
