"""Decomposition of a predicted trajectory's frame-to-frame motion against the ground truth.

The snippet ATE / RE say *how much* a trajectory is off; these figures say *how*:

- ``yaw_gain``: least-squares slope of the predicted per-frame yaw on the ground truth's
  (``sum(p g) / sum(g g)``): 1 is right, 0.04 means the turns are there but 25x too small,
  negative means turning the wrong way. ``yaw_corr``: their Pearson correlation.
  Yaw is the rotation about the camera's y axis (down in the KITTI camera frame, so a
  positive yaw turns the camera to the right), read from the relative rotation as
  ``atan2(R[0, 2], R[2, 2])``.
- ``rotation_error_deg``: median angle of ``R_gt^-1 R_pred`` per frame, in degrees.
- ``direction_error_deg``: median angle between the predicted and the ground-truth
  translation directions of each frame that moves (scale-free).
- ``lateral_lean_deg`` / ``vertical_lean_deg``: mean signed difference between the
  predicted and the ground-truth step directions over the moving frames, as azimuth
  (``atan2(x, z)``; positive = the predicted step leans to the right) and elevation
  (``atan2(-y, hypot(x, z))``; positive = up) in the frame's camera axes. The direction
  error above is unsigned and includes the scatter; a lean that stays on one side is the
  constant bias that bends a straight drive, the part of the error a snippet's scale
  cannot take up.
- ``step_spread``: coefficient of variation (std / mean) of the ratio of predicted to
  ground-truth step length over the moving frames: 0 is a trajectory whose speed profile
  is right up to one global scale; ``step_scale`` is the median of that ratio.

Frames are "moving" when the ground-truth step is longer than :data:`MIN_STEP_M`; turns
and direction need no movement. Inputs are (N, 4, 4) camera-to-world poses of the same
frames (KITTI convention), so relative motions are ``inv(P[i]) @ P[i+1]``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MIN_STEP_M", "relative_motions", "yaw_angles", "motion_diagnostics"]

#: Ground-truth steps shorter than this (metres) are "standing still" for the scale-free
#: translation figures (a direction of a 1 mm step is noise).
MIN_STEP_M = 0.05


def relative_motions(poses: np.ndarray) -> np.ndarray:
    """(N, 4, 4) camera-to-world poses -> (N-1, 4, 4) relative motions ``inv(P[i]) @ P[i+1]``."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) < 2:
        raise ValueError(f"relative_motions: poses must have shape (N>=2, 4, 4), got {poses.shape}")
    return np.linalg.inv(poses[:-1]) @ poses[1:]


def yaw_angles(motions: np.ndarray) -> np.ndarray:
    """(M, 4, 4) relative motions -> (M,) yaw about the camera's y axis, radians."""
    return np.arctan2(motions[:, 0, 2], motions[:, 2, 2])


def _azimuth_elevation(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) camera-frame translations -> azimuth ``atan2(x, z)`` (right positive) and
    elevation ``atan2(-y, hypot(x, z))`` (up positive; y points down), radians."""
    return np.arctan2(t[:, 0], t[:, 2]), np.arctan2(-t[:, 1], np.hypot(t[:, 0], t[:, 2]))


def _corr(a: np.ndarray, b: np.ndarray) -> float | None:
    a, b = a - a.mean(), b - b.mean()
    den = math.sqrt(float(a @ a) * float(b @ b))
    return None if den <= 0 else float(a @ b) / den


def motion_diagnostics(gt_poses: np.ndarray, pred_poses: np.ndarray) -> dict[str, float | int | None]:
    """The figures of the module docstring for two (N, 4, 4) trajectories of the same frames.

    Returns ``{yaw_gain, yaw_corr, rotation_error_deg, direction_error_deg,
    lateral_lean_deg, vertical_lean_deg, step_spread, step_scale, moving_frames, frames}``; a figure with no defined value (a ground truth
    that never turns or never moves, a prediction that never moves) is None.
    """
    gt_poses = np.asarray(gt_poses, dtype=np.float64)
    pred_poses = np.asarray(pred_poses, dtype=np.float64)
    if gt_poses.shape != pred_poses.shape:
        raise ValueError(f"motion_diagnostics: trajectories differ in shape: {gt_poses.shape} vs {pred_poses.shape}")
    g, p = relative_motions(gt_poses), relative_motions(pred_poses)
    yaw_g, yaw_p = yaw_angles(g), yaw_angles(p)
    gg = float(yaw_g @ yaw_g)
    yaw_gain = float(yaw_p @ yaw_g) / gg if gg > 0 else None

    r_err = np.einsum("nji,njk->nik", g[:, :3, :3], p[:, :3, :3])
    cos = np.clip((np.trace(r_err, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    rotation_error_deg = float(np.degrees(np.median(np.arccos(cos))))

    tg, tp = g[:, :3, 3], p[:, :3, 3]
    ng, np_ = np.linalg.norm(tg, axis=1), np.linalg.norm(tp, axis=1)
    moving = ng > MIN_STEP_M
    direction = lateral = vertical = spread = scale = None
    if moving.any():
        ok = moving & (np_ > 0)
        if ok.any():
            c = np.clip(np.sum(tg[ok] * tp[ok], axis=1) / (ng[ok] * np_[ok]), -1.0, 1.0)
            direction = float(np.degrees(np.median(np.arccos(c))))
            (az_g, el_g), (az_p, el_p) = _azimuth_elevation(tg[ok]), _azimuth_elevation(tp[ok])
            # Wrapped to (-180, 180]: a step predicted backwards is 180 degrees off, not 360.
            lateral = float(np.degrees(np.mean(np.angle(np.exp(1j * (az_p - az_g))))))
            vertical = float(np.degrees(np.mean(el_p - el_g)))
        ratio = np_[moving] / ng[moving]
        if ratio.mean() > 0:
            spread = float(ratio.std() / ratio.mean())
            scale = float(np.median(ratio))
    return {
        "yaw_gain": yaw_gain,
        "yaw_corr": _corr(yaw_p, yaw_g) if gg > 0 else None,
        "rotation_error_deg": rotation_error_deg,
        "direction_error_deg": direction,
        "lateral_lean_deg": lateral,
        "vertical_lean_deg": vertical,
        "step_spread": spread,
        "step_scale": scale,
        "moving_frames": int(moving.sum()),
        "frames": int(len(g)),
    }
