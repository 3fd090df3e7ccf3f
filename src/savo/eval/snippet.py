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

Reported: mean and population standard deviation over snippets (``ate_mean, ate_std,
re_mean, re_std``) and the number of snippets ``n``. Only snippets whose ``L`` frame
indices are consecutive and all present in both trajectories are evaluated.
"""

from __future__ import annotations

import numpy as np

from savo.errors import SavoError
from savo.eval.trajectory_match import match_trajectories, rotation_angle_np

__all__ = ["snippet_windows", "snippet_errors"]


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
