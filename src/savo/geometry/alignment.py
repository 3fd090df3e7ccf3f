"""Aligning an estimated trajectory to the ground truth before computing errors (numpy float64).

Monocular VO recovers a trajectory only up to scale (and, for absolute errors, up to the
choice of world frame), so evaluation aligns prediction and ground truth first:

- ``umeyama_alignment``: the closed-form least-squares similarity (or rigid) transform
  ``dst ~ s R src + t`` of Umeyama (1991), with the reflection fix.
- ``least_squares_scale``: the scale ``s`` minimising ``||gt - s pred||^2``.
- ``align_trajectory``: one of the alignment modes used by the evaluation code.
"""

from __future__ import annotations

from typing import Literal, NamedTuple, get_args

import numpy as np

from savo.errors import SavoError

__all__ = [
    "AlignmentError",
    "Alignment",
    "ALIGNMENT_MODES",
    "AlignmentMode",
    "umeyama_alignment",
    "least_squares_scale",
    "align_trajectory",
    "apply_alignment_to_poses",
]

#: Alignment modes of :func:`align_trajectory` (the Literal type, and the tuple of its values).
AlignmentMode = Literal["none", "scale", "scale_7dof", "6dof", "7dof"]
ALIGNMENT_MODES: tuple[AlignmentMode, ...] = get_args(AlignmentMode)


class AlignmentError(SavoError, ValueError):
    """The points cannot be aligned (too few, degenerate, non-finite or mismatched)."""


class Alignment(NamedTuple):
    positions: np.ndarray  # (N, 3) aligned predicted positions s R p + t
    R: np.ndarray  # (3, 3)
    t: np.ndarray  # (3,)
    s: float


def _as_points(x: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise AlignmentError(f"{name} must have shape (N, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise AlignmentError(f"{name} contains NaN or infinite values")
    return arr


def _as_pair(a: np.ndarray, b: np.ndarray, names: tuple[str, str]) -> tuple[np.ndarray, np.ndarray]:
    a, b = _as_points(a, names[0]), _as_points(b, names[1])
    if len(a) != len(b):
        raise AlignmentError(f"{names[0]} has {len(a)} points but {names[1]} has {len(b)}")
    return a, b


def umeyama_alignment(
    src: np.ndarray, dst: np.ndarray, with_scale: bool = True
) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares ``(R, t, s)`` minimising ``sum ||dst_i - (s R src_i + t)||^2``.

    Args:
        src: (N, 3) points to move (e.g. predicted positions), N >= 3.
        dst: (N, 3) target points (e.g. ground-truth positions).
        with_scale: estimate ``s`` (Sim(3)); otherwise ``s = 1`` (SE(3)).
    Returns:
        ``R`` (3, 3) proper rotation (det +1), ``t`` (3,), ``s`` float.
    Raises:
        AlignmentError (a ``ValueError``): fewer than 3 points, non-finite values, or all
        points of ``src`` or ``dst`` coinciding. Collinear points are accepted: the
        rotation about their line is then not determined and one minimiser is returned.
    """
    src, dst = _as_pair(src, dst, ("src", "dst"))
    n = len(src)
    if n < 3:
        raise AlignmentError(f"umeyama_alignment needs at least 3 point pairs, got {n}")
    mu_src, mu_dst = src.mean(0), dst.mean(0)
    src_c, dst_c = src - mu_src, dst - mu_dst
    var_src = float((src_c**2).sum() / n)
    scale_ref = max(float(np.abs(src).max()), 1.0)
    if var_src <= (1e-12 * scale_ref) ** 2:
        raise AlignmentError("umeyama_alignment: all src points coincide, the alignment is undetermined")
    if float((dst_c**2).sum() / n) <= (1e-12 * max(float(np.abs(dst).max()), 1.0)) ** 2:
        raise AlignmentError("umeyama_alignment: all dst points coincide, the alignment is undetermined")

    cov = dst_c.T @ src_c / n  # (3, 3) cross-covariance
    U, d, Vt = np.linalg.svd(cov)
    # Reflection fix: flip the weakest direction when U V^T would be a reflection.
    S = np.ones(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2] = -1.0
    R = (U * S) @ Vt
    s = float((d * S).sum() / var_src) if with_scale else 1.0
    t = mu_dst - s * R @ mu_src
    return R, t, s


def least_squares_scale(pred: np.ndarray, gt: np.ndarray) -> float:
    """``sum(gt . pred) / sum(pred . pred)``: the scale minimising ``||gt - s pred||^2``.

    pred, gt: (N, 3). Raises AlignmentError when ``pred`` is all zeros.

    >>> least_squares_scale(np.eye(3), 2.0 * np.eye(3))
    2.0
    """
    pred, gt = _as_pair(pred, gt, ("pred", "gt"))
    denom = float((pred * pred).sum())
    if denom <= 0.0:
        raise AlignmentError("least_squares_scale: pred is all zeros, the scale is undetermined")
    return float((gt * pred).sum() / denom)


def align_trajectory(pred_positions: np.ndarray, gt_positions: np.ndarray, mode: AlignmentMode) -> Alignment:
    """Align predicted positions to the ground truth.

    Args:
        pred_positions, gt_positions: (N, 3) camera centres.
        mode: ``none`` (identity); ``scale`` (least-squares scale only, about the origin);
            ``scale_7dof`` (Umeyama Sim(3), but apply only its scale); ``6dof`` (SE(3)
            Umeyama); ``7dof`` (full Sim(3) Umeyama).
    Returns:
        :class:`Alignment` ``(positions, R, t, s)`` with ``positions = s R pred + t``;
        it unpacks as ``aligned, R, t, s = align_trajectory(...)``.
    """
    if mode not in ALIGNMENT_MODES:
        raise AlignmentError(f"unknown alignment mode {mode!r}; choose one of {', '.join(ALIGNMENT_MODES)}")
    pred, gt = _as_pair(pred_positions, gt_positions, ("pred_positions", "gt_positions"))
    R, t, s = np.eye(3), np.zeros(3), 1.0
    if mode == "scale":
        s = least_squares_scale(pred, gt)
    elif mode == "scale_7dof":
        _, _, s = umeyama_alignment(pred, gt, with_scale=True)
    elif mode in ("6dof", "7dof"):
        R, t, s = umeyama_alignment(pred, gt, with_scale=(mode == "7dof"))
    aligned = s * pred @ R.T + t
    return Alignment(aligned, R, t, float(s))


def apply_alignment_to_poses(poses: np.ndarray, R: np.ndarray, t: np.ndarray, s: float) -> np.ndarray:
    """Apply a position alignment to (N, 4, 4) camera-to-world poses.

    The world frame moves by ``x -> s R x + t``: rotations become ``R @ R_i`` and
    positions ``s R p_i + t``, so camera orientations stay consistent with the positions.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise AlignmentError(f"poses must have shape (N, 4, 4), got {poses.shape}")
    out = poses.copy()
    out[:, :3, :3] = R @ poses[:, :3, :3]
    out[:, :3, 3] = s * poses[:, :3, 3] @ np.asarray(R).T + t
    return out
