"""The geometric targets' loss terms (not in the paper; ``loss.lambda_geo_*``, 0 = off).

``savo adapt`` gives the networks what the geometric stage of the same program measured on the
video (:mod:`savo.data.targets`): triangulated depths with a per-pixel confidence and the
confident steps' relative poses, in the trajectory's units (metres with ``--camera-height``).

- :func:`depth_target_error`: the confidence-weighted mean of ``|log d - log d*|`` over the
  pixels with a target (``depth_weight > 0``), all frames of the clips, at the finest scale:
  it teaches the depth its shape and its scale (the target's units);
- :func:`pose_target_errors`: for each consecutive pair (i, i+1) the network's ``T_i_{i+1}``
  against the target's ``inv(P_i) P_{i+1}``, weighted by the target step's confidence
  (``pose_weight[:, i+1]``): the rotation angle of ``R^T R*`` in **degrees** and the
  relative translation difference ``e = ||t - t*|| / ||t*||`` (free of the units; ``1 + log e``
  beyond 1; a step of no length, whose relative error is undefined, is left out); the training
  terms take each step's errors through a Huber loss (:data:`POSE_HUBER`).

Each returns the weighted mean and the weight it was taken over; with no weight (no target
in the batch, a texture-less video) the mean is an exact zero with no gradient, never NaN.
"""

from __future__ import annotations

import math

import torch

from savo.geometry.transforms import rotation_angle
from savo.utils.shapes import check_shape

__all__ = ["depth_target_error", "pose_target_errors", "MIN_STEP", "POSE_HUBER"]

#: Target steps shorter than this (in their units) have no usable relative translation error.
MIN_STEP = 1e-6
#: The loss form of the pose terms (``pose_target_errors(..., huber=POSE_HUBER)``): Huber with these
#: thresholds, degrees for the rotation and the relative translation error for the translation.
#: An absolute value has its kink at the answer: over a batch's few steps it kept the network's
#: pose jittering about its targets (07: 0.40 deg a step against them after 5 minutes, 0.13 in
#: the Huber form with the annealing; docs/experiments/real_video.md).
POSE_HUBER = (0.5, 0.2)


def _weighted_mean(err: torch.Tensor, w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    total = w.sum()
    if not bool(total > 0):
        return err.new_zeros(()), total
    return (err * w).sum() / total, total


def depth_target_error(depth: torch.Tensor, target: torch.Tensor, weight: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(weighted mean |log depth - log target|, total weight).

    Args:
        depth: (B, L, 1, H, W) positive predicted depth.
        target: (B, L, 1, H, W) target depth, 0 = none.
        weight: (B, L, 1, H, W) confidence in [0, 1] (0 where there is no target).
    """
    dims = check_shape("depth", depth, ("B", "L", 1, "H", "W"), "depth_target_error")
    check_shape("target", target, ("B", "L", 1, "H", "W"), "depth_target_error", dims)
    check_shape("weight", weight, ("B", "L", 1, "H", "W"), "depth_target_error", dims)
    d = depth.float()
    t = target.float()
    w = torch.where((t > 0) & torch.isfinite(t), weight.float().clamp(min=0.0), torch.zeros_like(t))
    err = (torch.log(d.clamp(min=1e-6)) - torch.log(t.clamp(min=1e-6))).abs()
    err = torch.where(w > 0, err, torch.zeros_like(err))  # a missing target's log never reaches the sum
    return _weighted_mean(err, w)


def pose_target_errors(
    T: torch.Tensor, poses: torch.Tensor, weight: torch.Tensor, eps: float = 1e-12, huber: tuple[float, float] | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(weighted mean rotation error in degrees, weighted mean relative translation error, total weight).

    Args:
        T: (B, L-1, 4, 4) the network's consecutive poses ``T_i_{i+1}``.
        poses: (B, L, 4, 4) the target's camera-to-world poses of the clip's frames.
        weight: (B, L) confidence of the target step into each frame (entry 0 unused).
        huber: None (the errors as they are) or the thresholds (rotation degrees, relative
            translation) of a per-step Huber loss, ``e^2 / (2 delta)`` below, ``e - delta / 2`` above
            (the training terms: :data:`POSE_HUBER`).
    """
    dims = check_shape("poses", poses, ("B", "L", 4, 4), "pose_target_errors")
    if dims["L"] < 2:
        z = T.new_zeros((), dtype=torch.float32)
        return z, z, z
    check_shape("T", T, ("B", dims["L"] - 1, 4, 4), "pose_target_errors", dims)
    check_shape("weight", weight, ("B", "L"), "pose_target_errors", dims)
    P = poses.double()
    target = (torch.linalg.inv(P[:, :-1]) @ P[:, 1:]).float()  # (B, L-1, 4, 4) T*_i_{i+1}
    Tn = T.float()
    w = weight[:, 1:].float().clamp(min=0.0)
    length = target[..., :3, 3].norm(dim=-1)
    usable = torch.isfinite(target).all(-1).all(-1) & (length > MIN_STEP)
    w = torch.where(usable, w, torch.zeros_like(w))
    target = torch.where(w[..., None, None] > 0, target, torch.eye(4, device=T.device).expand_as(target))
    R_err = Tn[..., :3, :3].transpose(-1, -2) @ target[..., :3, :3]
    rot = rotation_angle(R_err) * (180.0 / math.pi)
    dt = Tn[..., :3, 3] - target[..., :3, 3]
    rel = torch.sqrt((dt * dt).sum(-1) + eps) / length.clamp(min=MIN_STEP)
    # Beyond 1 (a step off by its own length) the error grows as 1 + log: bounded against an
    # outlier, with a gradient still (a clamp would leave a far-off translation untaught).
    trans = torch.where(rel < 1.0, rel, 1.0 + torch.log(rel.clamp(min=1.0)))
    if huber is not None:
        rot, trans = _huber(rot, huber[0]), _huber(trans, huber[1])
    r, total = _weighted_mean(rot, w)
    t, _ = _weighted_mean(trans, w)
    return r, t, total


def _huber(x: torch.Tensor, delta: float) -> torch.Tensor:
    return torch.where(x < delta, 0.5 * x * x / delta, x - 0.5 * delta)
