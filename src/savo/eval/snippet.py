"""SfMLearner's snippet ATE (the paper's Table 2), built from full trajectories.

A snippet is ``L`` consecutive frames (``L = 5`` in the paper; one snippet centred on each
frame with two neighbours on each side, so a sequence of N frames gives N - 4). Per snippet:

1. ground truth and prediction are re-expressed relative to the snippet's first frame:
   ``rel_j = inv(pose[first]) @ pose[j]``; positions ``g_j``, ``p_j`` are their translations;
2. the first positions are made to coincide (``p_j += g_0 - p_0``; both are zero after
   step 1, the step is kept for fidelity to the protocol);
3. least-squares scale ``s = sum(g . p) / sum(p . p)`` over the snippet's positions;
4. ``ATE = sqrt(sum_j ||s p_j - g_j||^2) / L``: the root of the summed squared error
   divided by the snippet length, not an RMSE: this is the number the published
   tables report (SfMLearner's ``compute_ate``);
5. rotation error ``RE = (1/L) sum_j angle(inv(R_gt_j) R_pred_j)`` (radians) of the
   re-expressed poses, the first frame (always 0) included, as SfMLearner-PyTorch's
   ``compute_pose_error`` defines it (angle by ``atan2``, exact near 0).

:func:`split_by_turning` divides the snippets into those whose ground truth turns and the
straight ones: a model that follows the turns but leans on the straights, and a
constant-velocity prior that is exact on the straights and blind to the turns, can have
the same mean.

Reported: mean and population standard deviation over snippets (``ate_mean, ate_std,
re_mean, re_std``) and the number of snippets ``n``. Only snippets whose ``L`` frame
indices are consecutive and all present in both trajectories are evaluated.
"""

from __future__ import annotations

import numpy as np

from savo.errors import SavoError
from savo.eval.motion_diagnostics import relative_motions, yaw_angles
from savo.eval.trajectory_match import match_trajectories, rotation_angle_np

__all__ = ["TURN_DEG", "snippet_windows", "snippet_errors", "split_by_turning"]

#: A snippet whose ground truth turns by more than this (degrees of yaw summed over its
#: steps, either way) is a turning one in :func:`split_by_turning`.
TURN_DEG = 2.0


def snippet_windows(indices: np.ndarray, length: int) -> np.ndarray:
    """(n, length) row positions into ``indices`` of every run of ``length`` consecutive
    frame indices (sorted ``indices``)."""
    indices = np.asarray(indices, dtype=np.int64)
    n = len(indices) - length + 1
    if n <= 0:
        return np.zeros((0, length), dtype=np.int64)
    starts = np.arange(n)
    ok = indices[starts + length - 1] - indices[starts] == length - 1  # no gap inside
    starts = starts[ok]
    return starts[:, None] + np.arange(length)[None, :]


def snippet_errors(
    gt_poses: np.ndarray,
    gt_indices: np.ndarray,
    pred_poses: np.ndarray,
    pred_indices: np.ndarray,
    length: int = 5,
    pred_name: str | None = None,
    details: bool = False,
) -> dict:
    """Snippet ATE / RE of the prediction (the protocol of the module docstring).

    Args:
        gt_poses, pred_poses: (N, 4, 4) / (M, 4, 4) camera-to-world poses.
        gt_indices, pred_indices: their frame indices; frames are matched by index.
        length: snippet length L >= 2.
    Returns:
        ``{ate_mean, ate_std, re_mean (rad), re_std (rad), re_mean_deg, re_std_deg, n}``; with ``details``, also
        ``details = {ate (n,), re (n,), first_frame (n,)}``.
    """
    if length < 2:
        raise SavoError(f"snippet length must be at least 2, got {length}")
    matched = match_trajectories(gt_poses, gt_indices, pred_poses, pred_indices, pred_name)
    windows = snippet_windows(matched.indices, length)
    if len(windows) == 0:
        raise SavoError(f"no run of {length} consecutive frames in the prediction: no snippet to evaluate")
    gt_w = matched.gt[windows]  # (n, L, 4, 4)
    pred_w = matched.pred[windows]
    gt_rel = np.linalg.inv(gt_w[:, :1]) @ gt_w
    pred_rel = np.linalg.inv(pred_w[:, :1]) @ pred_w
    g = gt_rel[:, :, :3, 3]  # (n, L, 3)
    p = pred_rel[:, :, :3, 3]
    p = p + (g[:, :1] - p[:, :1])
    pp = np.sum(p * p, axis=(1, 2))
    # A motionless predicted snippet (p = 0) has the same error for every scale.
    scale = np.where(pp > 0, np.sum(g * p, axis=(1, 2)) / np.where(pp > 0, pp, 1.0), 1.0)
    residual = scale[:, None, None] * p - g
    ate = np.sqrt(np.sum(residual**2, axis=(1, 2))) / length
    R_err = np.linalg.inv(gt_rel[:, :, :3, :3]) @ pred_rel[:, :, :3, :3]
    re = rotation_angle_np(R_err).mean(axis=1)
    result = {
        "ate_mean": float(ate.mean()),
        "ate_std": float(ate.std()),
        "re_mean": float(re.mean()),
        "re_std": float(re.std()),
        "re_mean_deg": float(np.degrees(re.mean())),
        "re_std_deg": float(np.degrees(re.std())),
        "n": int(len(ate)),
    }
    if details:
        result["details"] = {"ate": ate, "re": re, "first_frame": matched.indices[windows[:, 0]]}
    return result


def split_by_turning(
    gt_poses: np.ndarray, first_frames: np.ndarray, ate: np.ndarray, length: int = 5, turn_deg: float = TURN_DEG
) -> dict:
    """Mean snippet ATE over the turning and over the straight snippets.

    Args:
        gt_poses: (N, 4, 4) camera-to-world ground truth of frames ``0 .. N-1``.
        first_frames, ate: (n,) each snippet's first frame index and its ATE
            (``snippet_errors(..., details=True)["details"]``).
        length: the snippets' length.
        turn_deg: a snippet turns when the ground truth's ``|yaw|`` summed over its
            ``length - 1`` steps exceeds this.
    Returns:
        ``{turn_deg, turning: {n, ate_mean}, straight: {n, ate_mean}}``; ``ate_mean`` is None
        where ``n`` is 0.
    """
    first_frames = np.asarray(first_frames, dtype=np.int64)
    ate = np.asarray(ate, dtype=np.float64)
    if first_frames.shape != ate.shape or first_frames.ndim != 1:
        raise ValueError(f"split_by_turning: first_frames {first_frames.shape} and ate {ate.shape} must be the same (n,)")
    yaw = np.abs(np.degrees(yaw_angles(relative_motions(gt_poses))))
    if len(first_frames) and (first_frames.min() < 0 or first_frames.max() + length - 1 > len(yaw)):
        raise ValueError(f"split_by_turning: a snippet of {length} frames runs past the {len(gt_poses)} ground-truth poses")
    turned = np.array([yaw[f : f + length - 1].sum() for f in first_frames], dtype=np.float64)
    turning = turned > turn_deg

    def group(sel: np.ndarray) -> dict:
        n = int(sel.sum())
        return {"n": n, "ate_mean": float(ate[sel].mean()) if n else None}

    return {"turn_deg": float(turn_deg), "turning": group(turning), "straight": group(~turning)}
