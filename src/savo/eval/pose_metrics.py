"""The entry point of the pose protocols, :func:`evaluate_pose`, and full-trajectory ATE.

Poses are (N, 4, 4) camera-to-world transforms (KITTI convention) as read by
:func:`savo.io.poses.read_trajectory`; frames are matched by index, so an indexed
(13-column) prediction is evaluated only on the frames it lists.

Protocols (see their modules):

- ``snippet`` (:mod:`savo.eval.snippet`): SfMLearner's 5-frame ATE of the paper's Table 2;
- ``kitti`` (:mod:`savo.eval.kitti_odometry_metrics`): the KITTI odometry devkit's
  t_err / r_err over 100-800 m segments, plus ATE and RPE, as kitti-odom-eval reports them.

Frame matching and the rotation angles the protocols share are in
:mod:`savo.eval.trajectory_match` (re-exported here).

Full-trajectory ATE (:func:`absolute_trajectory_error`) is the RMSE of the camera
positions after an alignment of :func:`savo.geometry.alignment.align_trajectory`; it
agrees with evo's APE (translation part) with SE(3) / Sim(3) Umeyama alignment.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from savo.errors import SavoError
from savo.eval.kitti_odometry_metrics import kitti_odometry_errors
from savo.eval.snippet import snippet_errors
from savo.eval.trajectory_match import (  # re-exported: the shared helpers used to live here
    MatchedTrajectories,
    devkit_rotation_angle,
    match_trajectories,
    rotation_angle_np,
)

if TYPE_CHECKING:  # savo.geometry loads torch; the type is only needed by annotations
    from savo.geometry.alignment import AlignmentMode

__all__ = [
    "POSE_PROTOCOLS",
    "MatchedTrajectories",
    "match_trajectories",
    "devkit_rotation_angle",
    "rotation_angle_np",
    "absolute_trajectory_error",
    "evaluate_pose",
]

POSE_PROTOCOLS = ("kitti", "snippet")


def absolute_trajectory_error(gt_positions: np.ndarray, pred_positions: np.ndarray, align: AlignmentMode = "7dof") -> float:
    """RMSE (same unit as gt) of the camera positions after aligning the prediction.

    gt_positions, pred_positions: (N, 3) matched positions. ``align``: ``none``, ``scale``,
    ``scale_7dof``, ``6dof`` (SE(3) Umeyama) or ``7dof`` (Sim(3) Umeyama).
    """
    # savo.geometry loads torch: imported on use, so savo.eval loads without it
    from savo.geometry.alignment import align_trajectory

    aligned = align_trajectory(pred_positions, gt_positions, align).positions
    err = aligned - np.asarray(gt_positions, dtype=np.float64)
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def evaluate_pose(
    gt,
    pred,
    protocol: str = "kitti",
    align: AlignmentMode | None = None,
    snippet_length: int = 5,
    pred_name: str | None = None,
    details: bool = False,
) -> dict:
    """Evaluate a predicted :class:`~savo.io.poses.Trajectory` against the ground truth.

    Args:
        gt, pred: trajectories (``poses`` (N,4,4) camera-to-world and frame ``indices``).
        protocol: ``kitti`` or ``snippet``.
        align: kitti protocol only (default ``scale``); the snippet protocol fits its own
            per-snippet scale and accepts only ``None``.
        snippet_length: frames per snippet (snippet protocol).
        details: also return the per-segment / per-snippet arrays (for plots).
    Returns:
        snippet: ``{ate_mean, ate_std, re_mean, re_std, n}``;
        kitti: ``{t_err, r_err, ate, rpe_trans, rpe_rot}`` (see the protocol modules); with
        ``details`` the extra arrays are under ``"details"``.
    """
    if protocol not in POSE_PROTOCOLS:
        raise SavoError(f"unknown pose protocol {protocol!r}; choose one of {', '.join(POSE_PROTOCOLS)}")
    if protocol == "snippet":
        if align not in (None,):
            raise SavoError("the snippet protocol fits a least-squares scale per snippet; --align does not apply")
        return snippet_errors(
            gt.poses, gt.indices, pred.poses, pred.indices, length=snippet_length, pred_name=pred_name, details=details
        )
    return kitti_odometry_errors(
        gt.poses, gt.indices, pred.poses, pred.indices, align=align or "scale", pred_name=pred_name, details=details
    )
