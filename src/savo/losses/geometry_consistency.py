"""Geometry consistency of consecutive depths (not in the paper; ``loss.lambda_gc``).

The scale-consistency term of Bian et al. (NeurIPS 2019, "Unsupervised Scale-consistent
Depth and Ego-motion Learning from Monocular Video"): a target pixel's point, moved into
the source camera by the predicted motion, has a depth there (``computed``); the source
frame's own depth map, read where that point projects, has another (``sampled``). Their
normalised difference

    diff = |computed - sampled| / (computed + sampled)        (in [0, 1))

is scale-free, so the term does not pull the global scale; it makes each frame's depth
agree in scale with its neighbour's through the motion between them. Why savo has it: a
monocular pose fits the depth of the frame it is warped into, so a depth scale that
wanders from frame to frame makes the step lengths wander with it (the step-length spread
of ``savo.eval.motion_diagnostics``). Measured on the synthetic world, that is not what
happens (the depth's scale changes by 2-3 % between frames, the steps by 9-15 %) and the
term did not help (docs/deviations.md, "Seventh round"); it is off in every preset.

Inputs are what :func:`savo.geometry.warp_depth` returns for the pairs.
"""

from __future__ import annotations

import torch

from savo.utils.shapes import check_shape

__all__ = ["depth_inconsistency", "geometry_consistency_loss"]


def depth_inconsistency(computed: torch.Tensor, sampled: torch.Tensor) -> torch.Tensor:
    """``|computed - sampled| / (computed + sampled)`` per pixel, (N, 1, H, W) -> (N, 1, H, W).

    Both depths must be positive where the result is used (mask with ``valid``); the
    denominator is clamped away from 0 so invalid pixels stay finite.

    >>> float(depth_inconsistency(torch.full((1, 1, 1, 1), 3.0), torch.full((1, 1, 1, 1), 1.0)))
    0.5
    """
    dims = check_shape("computed", computed, ("N", 1, "H", "W"), "depth_inconsistency")
    check_shape("sampled", sampled, ("N", 1, "H", "W"), "depth_inconsistency", dims)
    return (computed - sampled).abs() / (computed + sampled).clamp(min=1e-6)


def geometry_consistency_loss(computed: torch.Tensor, sampled: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean :func:`depth_inconsistency` over the valid pixels (a scalar; 0 where none is valid).

    Args:
        computed, sampled: (N, 1, H, W) depths of :func:`savo.geometry.warp_depth`.
        valid: (N, 1, H, W) 0/1 mask of the pixels that project inside the source frame.
    """
    diff = depth_inconsistency(computed.float(), sampled.float())
    check_shape("valid", valid, tuple(diff.shape), "geometry_consistency_loss")
    valid = valid.to(diff.dtype)
    return (diff * valid).sum() / valid.sum().clamp(min=1.0)
