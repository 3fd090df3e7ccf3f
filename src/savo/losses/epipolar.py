"""Flow-epipolar loss on the consecutive poses (not in the paper; see docs/deviations.md).

The photometric loss sees the direction of the translation only through the depth, and a
sideways lean of 1-2 degrees can be paid for by the depth (the rotation-translation
ambiguity of a narrow view). The optical flow the model already reads gives two-view
correspondences whose epipolar constraint ``p_s^T F p_t = 0`` holds whatever the depth
(:mod:`savo.geometry.epipolar`), so it pins the direction of the translation and the
rotation directly. Every pixel of the source frame whose flow lands inside the target
frame is a correspondence; its Sampson distance ``d`` (pixels) enters as
``log(1 + d / scale)``, robust to the flow's outliers (occlusions, untextured sky).
"""

from __future__ import annotations

import torch

from savo.geometry.camera import pixel_grid
from savo.geometry.epipolar import fundamental_from_pose, sampson_distance
from savo.geometry.precision import full_precision
from savo.utils.shapes import check_shape

__all__ = ["epipolar_loss"]


@full_precision
def epipolar_loss(flows: torch.Tensor, T: torch.Tensor, K: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """Mean robust Sampson distance of the flow's correspondences to the predicted poses.

    Args:
        flows: (B, L, 2, H, W) normalised flows, ``flows[:, t] = F(I_{t-1}, I_t)`` on the
            grid of ``I_{t-1}`` (:mod:`savo.geometry.flow`); ``flows[:, 0]`` is unused.
        T: (B, L-1, 4, 4) consecutive poses, ``T[:, i] = T_{i}_{i+1}`` (maps points of frame
            i+1 into frame i).
        K: (B, 3, 3) intrinsics at the flow's resolution.
        scale: pixels at which the penalty turns from linear to logarithmic.
    Returns:
        scalar: mean over the pairs' in-frame pixels of ``log(1 + d / scale)``; 0 for poses
        that fit the flow exactly.
    """
    dims = check_shape("flows", flows, ("B", "L", 2, "H", "W"), "epipolar_loss")
    check_shape("T", T, ("B", dims["L"] - 1, 4, 4), "epipolar_loss", dims, context=" (L-1 consecutive poses)")
    check_shape("K", K, ("B", 3, 3), "epipolar_loss", dims)
    b, n_frames, _, h, w = flows.shape
    pairs = n_frames - 1
    size = flows.new_tensor([w, h]).view(1, 1, 2, 1, 1)
    flow_px = (flows[:, 1:] * size).reshape(b * pairs, 2, h * w).transpose(1, 2)  # (BP, HW, 2)
    p_src = pixel_grid(h, w, flows.device, flows.dtype)[:2].reshape(2, h * w).T.expand(b * pairs, -1, -1)
    p_tgt = p_src + flow_px
    inside = ((p_tgt[..., 0] >= 0) & (p_tgt[..., 0] <= w - 1) & (p_tgt[..., 1] >= 0) & (p_tgt[..., 1] <= h - 1)).to(flows.dtype)
    F = fundamental_from_pose(T.reshape(b * pairs, 4, 4), K[:, None].expand(b, pairs, 3, 3).reshape(b * pairs, 3, 3))
    penalty = torch.log1p(sampson_distance(F, p_src, p_tgt) / scale)
    return (penalty * inside).sum() / inside.sum().clamp_min(1.0)
