"""KITTI odometry metrics as the devkit defines them and kitti-odom-eval applies them.

Steps of :func:`kitti_odometry_errors`:

1. both trajectories are re-expressed relative to the first predicted frame ``f0``:
   ``pred_i <- inv(pred_f0) @ pred_i``, ``gt_i <- inv(gt_f0) @ gt_i``;
2. alignment of the predicted frames' positions to the ground truth (``align``):
   ``none``; ``scale`` (least-squares scale of the positions, about the origin);
   ``scale_7dof`` (Umeyama Sim(3), only its scale applied); ``6dof`` (SE(3) Umeyama);
   ``7dof`` (full Sim(3)). Rotations and translations move with the world frame
   (``R @ R_i``, ``s R p_i + t``);
3. segments: path length accumulated over all ground-truth frames; a segment starts at
   every 10th ground-truth frame and has length 100, 200, ..., 800 m; its last frame is
   the first one whose distance exceeds the start's distance + length; it counts when
   both ends have predictions. Its error is
   ``E = inv(inv(P_first) @ P_last) @ (inv(G_first) @ G_last)``, with
   ``t_err = ||trans(E)|| / length`` and ``r_err = angle(E) / length`` (devkit angle
   ``acos(clip((trace - 1) / 2, -1, 1))``);
4. ``t_err`` = mean segment ``t_err`` x 100 (%), ``r_err`` = mean segment ``r_err`` in
   degrees per 100 m (``/ pi * 180 * 100``), both ``None`` when the trajectory is too
   short for a single 100 m segment;
5. ``ate`` = RMSE (m) of the aligned predicted positions;
   ``rpe_trans`` (m) / ``rpe_rot`` (deg) = mean translation / rotation of
   ``inv(inv(G_i) G_j) @ (inv(P_i) P_j)`` over consecutive predicted frames ``(i, j)``.

Inverses are general 4x4 inverses (``np.linalg.inv``), as in the devkit: the published
ground-truth rotations are orthonormal only to ~1e-7, and a transpose would turn that
into a spurious ~0.015 deg/100 m rotation error on a perfect prediction.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from savo.errors import SavoError
from savo.eval.trajectory_match import devkit_rotation_angle, match_trajectories

if TYPE_CHECKING:  # savo.geometry loads torch; the type is only needed by annotations
    from savo.geometry.alignment import AlignmentMode

__all__ = ["SEGMENT_LENGTHS", "STEP_SIZE", "trajectory_distances", "segment_errors", "kitti_odometry_errors"]

SEGMENT_LENGTHS = (100, 200, 300, 400, 500, 600, 700, 800)
STEP_SIZE = 10


def trajectory_distances(poses: np.ndarray) -> np.ndarray:
    """(N,) path length (m) from the first pose to each pose along (N, 4, 4) poses."""
    pos = np.asarray(poses, dtype=np.float64)[:, :3, 3]
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def segment_errors(
    gt_poses: np.ndarray,
    pred_poses: np.ndarray,
    has_pred: np.ndarray,
    lengths: tuple[int, ...] = SEGMENT_LENGTHS,
    step: int = STEP_SIZE,
) -> np.ndarray:
    """Devkit segment errors.

    Args:
        gt_poses: (N, 4, 4) all ground-truth poses, in frame order.
        pred_poses: (N, 4, 4) the predicted pose of each ground-truth row (any value
            where ``has_pred`` is False).
        has_pred: (N,) bool, rows with a prediction.
    Returns:
        (S, 5) rows ``first_row, r_err (rad/m), t_err (m/m), length (m), speed (m/s at 10 Hz)``,
        ordered by first row, then length (the devkit's order).
    """
    gt_poses = np.asarray(gt_poses, dtype=np.float64)
    pred_poses = np.asarray(pred_poses, dtype=np.float64)
    has_pred = np.asarray(has_pred, dtype=bool)
    n = len(gt_poses)
    dist = trajectory_distances(gt_poses)
    starts = np.arange(0, n, step)
    firsts, lasts, seg_len = [], [], []
    for length in lengths:
        # dist is non-decreasing: the first frame beyond start + length by bisection.
        last = np.searchsorted(dist, dist[starts] + length, side="right")
        ok = last < n
        ok[ok] &= has_pred[starts[ok]] & has_pred[last[ok]]
        firsts.append(starts[ok])
        lasts.append(last[ok])
        seg_len.append(np.full(int(ok.sum()), float(length)))
    first, last, seg_len = np.concatenate(firsts), np.concatenate(lasts), np.concatenate(seg_len)
    order = np.lexsort((seg_len, first))
    first, last, seg_len = first[order], last[order], seg_len[order]
    if len(first) == 0:
        return np.zeros((0, 5))
    delta_gt = np.linalg.inv(gt_poses[first]) @ gt_poses[last]
    delta_pred = np.linalg.inv(pred_poses[first]) @ pred_poses[last]
    err = np.linalg.inv(delta_pred) @ delta_gt
    r_err = devkit_rotation_angle(err[:, :3, :3])
    t_err = np.linalg.norm(err[:, :3, 3], axis=1)
    speed = seg_len / (0.1 * (last - first + 1))
    return np.stack([first.astype(np.float64), r_err / seg_len, t_err / seg_len, seg_len, speed], axis=1)


def kitti_odometry_errors(
    gt_poses: np.ndarray,
    gt_indices: np.ndarray,
    pred_poses: np.ndarray,
    pred_indices: np.ndarray,
    align: AlignmentMode = "scale",
    pred_name: str | None = None,
    details: bool = False,
    segment_lengths: tuple[float, ...] = SEGMENT_LENGTHS,
) -> dict:
    """KITTI odometry errors (steps in the module docstring).

    Args:
        gt_poses: (N, 4, 4) ground truth with frame indices ``gt_indices`` (all frames:
            the path length is measured over them).
        pred_poses: (M, 4, 4) prediction with frame indices ``pred_indices`` (a subset).
        align: ``none | scale | scale_7dof | 6dof | 7dof``.
        segment_lengths: the segments' lengths in metres (the devkit's 100-800 m; a drive
            shorter than 100 m needs shorter ones, and the figures are then not the
            leaderboard's).
    Returns:
        ``{t_err (%), r_err (deg/100 m), ate (m), rpe_trans (m), rpe_rot (deg)}``; with
        ``details``: ``details = {segments (S, 5) as segment_errors, gt_positions (N, 3),
        pred_positions (M, 3) aligned, pred_indices (M,), align: (R, t, s)}``.
    """
    # savo.geometry loads torch: imported on use, so savo.eval loads without it
    from savo.geometry.alignment import ALIGNMENT_MODES, align_trajectory, apply_alignment_to_poses

    if align not in ALIGNMENT_MODES:
        raise SavoError(f"unknown alignment {align!r}; choose one of {', '.join(ALIGNMENT_MODES)}")
    gt_order = np.argsort(np.asarray(gt_indices), kind="stable")
    gt_all = np.asarray(gt_poses, dtype=np.float64)[gt_order]
    gt_idx = np.asarray(gt_indices, dtype=np.int64)[gt_order]
    matched = match_trajectories(gt_all, gt_idx, pred_poses, pred_indices, pred_name)
    if len(matched.indices) < 2:
        raise SavoError("the prediction has fewer than 2 frames: nothing to evaluate")

    # 1. relative to the first predicted frame
    row_of = {int(k): i for i, k in enumerate(gt_idx)}
    gt_all = np.linalg.inv(matched.gt[0]) @ gt_all
    pred = np.linalg.inv(matched.pred[0]) @ matched.pred
    pred_rows = np.array([row_of[int(k)] for k in matched.indices], dtype=np.int64)
    gt_matched = gt_all[pred_rows]

    # 2. alignment
    alignment = align_trajectory(pred[:, :3, 3], gt_matched[:, :3, 3], align)
    pred = apply_alignment_to_poses(pred, alignment.R, alignment.t, alignment.s)

    # 3-4. segment errors
    pred_on_rows = np.tile(np.eye(4), (len(gt_all), 1, 1))
    pred_on_rows[pred_rows] = pred
    has_pred = np.zeros(len(gt_all), dtype=bool)
    has_pred[pred_rows] = True
    segments = segment_errors(gt_all, pred_on_rows, has_pred, lengths=segment_lengths)
    if len(segments):
        t_err = float(segments[:, 2].mean() * 100.0)
        r_err = float(segments[:, 1].mean() / np.pi * 180.0 * 100.0)
    else:
        t_err = r_err = None

    # 5. ATE and RPE
    err = pred[:, :3, 3] - gt_matched[:, :3, 3]
    ate = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    gt_rel = np.linalg.inv(gt_matched[:-1]) @ gt_matched[1:]
    pred_rel = np.linalg.inv(pred[:-1]) @ pred[1:]
    rel_err = np.linalg.inv(gt_rel) @ pred_rel
    rpe_trans = float(np.linalg.norm(rel_err[:, :3, 3], axis=1).mean())
    rpe_rot = float(np.degrees(devkit_rotation_angle(rel_err[:, :3, :3])).mean())

    result: dict = {"t_err": t_err, "r_err": r_err, "ate": ate, "rpe_trans": rpe_trans, "rpe_rot": rpe_rot}
    if details:
        result["details"] = {
            "segments": segments,
            "gt_positions": gt_all[:, :3, 3],
            "pred_positions": pred[:, :3, 3],
            "pred_indices": matched.indices,
            "align": (alignment.R, alignment.t, alignment.s),
        }
    return result
