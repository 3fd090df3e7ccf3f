"""Trajectory metrics shared by the pose protocols, and the entry point :func:`evaluate_pose`.

Poses are (N, 4, 4) camera-to-world transforms (KITTI convention) as read by
:func:`savo.io.poses.read_trajectory`; frames are matched by index, so an indexed
(13-column) prediction is evaluated only on the frames it lists.

Protocols (see their modules):

- ``snippet`` (:mod:`savo.eval.snippet`): SfMLearner's 5-frame ATE of the paper's Table 2;
- ``kitti`` (:mod:`savo.eval.kitti_odometry_metrics`): the KITTI odometry devkit's
  t_err / r_err over 100-800 m segments, plus ATE and RPE, as kitti-odom-eval reports them.

Full-trajectory ATE (:func:`absolute_trajectory_error`) is the RMSE of the camera
positions after an alignment of :func:`savo.geometry.alignment.align_trajectory`; it
agrees with evo's APE (translation part) with SE(3) / Sim(3) Umeyama alignment.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from savo.errors import DataError, SavoError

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


class MatchedTrajectories(NamedTuple):
    gt: np.ndarray  # (M, 4, 4) ground-truth poses of the matched frames
    pred: np.ndarray  # (M, 4, 4) predicted poses of the matched frames
    indices: np.ndarray  # (M,) frame indices, increasing


def devkit_rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle (radians) as the KITTI devkit computes it:
    ``acos(clip((trace(R) - 1) / 2, -1, 1))``. R: (..., 3, 3) (or 4x4, only the top-left is read)."""
    R = np.asarray(R, dtype=np.float64)
    d = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    return np.arccos(np.clip(d, -1.0, 1.0))


def rotation_angle_np(R: np.ndarray) -> np.ndarray:
    """Rotation angle (radians) of (..., 3, 3) matrices via ``atan2(|axis*sin|, cos)``:
    the same angle as :func:`devkit_rotation_angle`, accurate also near 0 and pi."""
    import torch

    from savo.geometry import rotation_angle

    R = torch.from_numpy(np.ascontiguousarray(R, dtype=np.float64)[..., :3, :3])
    return rotation_angle(R).numpy()


def match_trajectories(
    gt_poses: np.ndarray,
    gt_indices: np.ndarray,
    pred_poses: np.ndarray,
    pred_indices: np.ndarray,
    pred_name: str | None = None,
) -> MatchedTrajectories:
    """The frames of the prediction, with their ground truth.

    Every predicted frame must exist in the ground truth (a DataError naming
    ``pred_name`` and the first foreign frames otherwise).
    """
    gt_indices = np.asarray(gt_indices, dtype=np.int64)
    pred_indices = np.asarray(pred_indices, dtype=np.int64)
    gt_pos = {int(k): i for i, k in enumerate(gt_indices)}
    missing = [int(k) for k in pred_indices if int(k) not in gt_pos]
    if missing:
        raise DataError(
            pred_name,
            f"{len(missing)} predicted frame(s) have no ground truth (first: {missing[:5]}); "
            f"the ground truth covers frames {int(gt_indices.min())}-{int(gt_indices.max())}",
        )
    order = np.argsort(pred_indices, kind="stable")
    pred_indices = pred_indices[order]
    rows = np.array([gt_pos[int(k)] for k in pred_indices], dtype=np.int64)
    return MatchedTrajectories(
        np.asarray(gt_poses, dtype=np.float64)[rows], np.asarray(pred_poses, dtype=np.float64)[order], pred_indices
    )


def absolute_trajectory_error(gt_positions: np.ndarray, pred_positions: np.ndarray, align: str = "7dof") -> float:
    """RMSE (same unit as gt) of the camera positions after aligning the prediction.

    gt_positions, pred_positions: (N, 3) matched positions. ``align``: ``none``, ``scale``,
    ``scale_7dof``, ``6dof`` (SE(3) Umeyama) or ``7dof`` (Sim(3) Umeyama).
    """
    from savo.geometry.alignment import align_trajectory

    aligned = align_trajectory(pred_positions, gt_positions, align).positions
    err = aligned - np.asarray(gt_positions, dtype=np.float64)
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def evaluate_pose(
    gt,
    pred,
    protocol: str = "kitti",
    align: str | None = None,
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
        from savo.eval.snippet import snippet_errors

        return snippet_errors(
            gt.poses, gt.indices, pred.poses, pred.indices, length=snippet_length, pred_name=pred_name, details=details
        )
    from savo.eval.kitti_odometry_metrics import kitti_odometry_errors

    return kitti_odometry_errors(
        gt.poses, gt.indices, pred.poses, pred.indices, align=align or "scale", pred_name=pred_name, details=details
    )
