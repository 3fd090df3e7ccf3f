"""Trajectory matching and rotation angles shared by the pose protocols.

Poses are (N, 4, 4) camera-to-world transforms (KITTI convention) as read by
:func:`savo.io.poses.read_trajectory`; frames are matched by index, so an indexed
(13-column) prediction is evaluated only on the frames it lists. Used by the snippet
protocol (:mod:`savo.eval.snippet`), the KITTI protocol
(:mod:`savo.eval.kitti_odometry_metrics`) and their dispatcher
(:func:`savo.eval.pose_metrics.evaluate_pose`), which re-exports these names.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from savo.errors import DataError

__all__ = ["MatchedTrajectories", "match_trajectories", "devkit_rotation_angle", "rotation_angle_np"]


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
    # torch and savo.geometry are imported on use, so savo.eval loads without them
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
