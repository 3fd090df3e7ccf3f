"""A no-sideslip prior for a camera on a car (not in the paper; ``loss.lambda_slip``).

A car's wheels do not slide sideways: over one frame it moves along an arc, and the chord
of an arc that turns by ``yaw`` points ``yaw / 2`` off the heading it started with. So the
horizontal part of a frame's translation ``t = (tx, ty, tz)`` (KITTI camera axes: x right,
y down, z forward) lies on the line at azimuth ``yaw / 2``, whatever the speed. The term
penalises the sine of the angle between ``(tx, tz)`` and that line:

    L_slip = mean_i |tx cos(yaw/2) - tz sin(yaw/2)| / (||(tx, tz)|| + eps)

where ``yaw = atan2(R[0, 2], R[2, 2])`` of ``T_{i}_{i+1}``. It is scale-free (monocular
translations have no metric scale), does not care whether the step goes forwards or
backwards, and leaves the height of the step free (roads go up and down).

Why: a sideways step and a yaw move the image of points at one depth alike (the
rotation-translation ambiguity of a narrow view), and the photometric loss rises only
about 1 % when the translation leans 1 degree with the model's own depth
(``docs/experiments/rounds.md``, the translation's direction). Trained models lean to one
side on straight road, which is most of their snippet ATE there. The prior names the answer
a car gives.

What it assumes: the camera looks along the car's axis and sits at the point that does
not slide (the rear axle's middle). A camera ahead of the axle by ``d`` moves sideways by
about ``d * yaw`` in a turn: on KITTI's sequence 07 the ground truth's chords lie
-2.7 ± 4.7 degrees off ``yaw / 2`` in turns of more than 1 degree a frame and ±0.8 on
straight road; in the synthetic world, whose camera follows its path's tangent, within
0.1 degree everywhere. A hand-held or drone video has no such constraint: leave it at 0.
"""

from __future__ import annotations

import torch

from savo.utils.shapes import check_shape

__all__ = ["sideslip_penalty"]


def sideslip_penalty(T: torch.Tensor, eps: float = 1e-3) -> torch.Tensor:
    """Mean |sine| of the angle between each step's horizontal translation and its chord line.

    Args:
        T: (B, N, 4, 4) consecutive transforms, ``T[:, i] = T_{i}_{i+1}`` (points of frame
            i+1 into frame i), camera axes x right, y down, z forward.
        eps: added to the horizontal step length (in the translation's units), so that the
            term stays finite at zero motion.
    Returns:
        scalar in [0, 1): 0 when every step moves along the chord of its own turn.

    >>> T = torch.eye(4).repeat(1, 2, 1, 1)
    >>> T[0, :, 2, 3] = 1.0  # straight ahead
    >>> T[0, 1, 0, 3] = 1.0  # the second step 45 degrees to the right, without turning
    >>> round(float(sideslip_penalty(T, eps=0.0)), 4)  # (0 + sin 45) / 2
    0.3536
    """
    check_shape("T", T, ("B", "N", 4, 4), "sideslip_penalty")
    T = T.float()
    half_yaw = 0.5 * torch.atan2(T[..., 0, 2], T[..., 2, 2])
    tx, tz = T[..., 0, 3], T[..., 2, 3]
    sideways = tx * torch.cos(half_yaw) - tz * torch.sin(half_yaw)
    return (sideways.abs() / (torch.sqrt(tx * tx + tz * tz) + eps)).mean()
