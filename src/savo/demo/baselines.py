"""Baselines of the demo: what a model that learned nothing would score.

Depth (evaluated with the same per-image median scaling as every model):

- :func:`train_mean_depth`: the paper's Table 1 first row ("train set mean"): every pixel of
  every test image is predicted as the mean ground-truth depth over the training set. After
  per-image median scaling any constant gives the same numbers, so this is *the
  constant-depth baseline*; the value itself only fixes the (irrelevant) pre-scaling.

Pose (trajectories are (N, 4, 4) camera-to-world, ``pose[0] = I``,
``pose[t] = pose[t-1] @ T_{t-1}_t``):

- :func:`zero_motion_trajectory`: every relative pose is the identity; the camera stays at
  the origin. Every predicted position is 0, so a least-squares scale ``sum(g.p)/sum(p.p)``
  is undetermined (``p.p = 0``); any scale gives the same aligned positions (all 0), so the
  errors are those of scale 0: snippet ATE ``sqrt(sum_j ||g_j||^2) / L`` and KITTI metrics
  with ``align=none`` (see :mod:`savo.demo.pipeline`).
- :func:`constant_velocity_trajectory` with :func:`mean_relative_motion`: every relative pose
  is the *training set's* mean ground-truth step ``T_{t-1}_t`` (mean translation, rotation
  ``exp(mean log R)``), so no statistic of the test sequence leaks into it.
"""

from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np

__all__ = [
    "zero_motion_trajectory",
    "mean_relative_motion",
    "constant_velocity_trajectory",
    "train_mean_depth",
    "constant_depth_predictions",
]


def zero_motion_trajectory(num_frames: int) -> np.ndarray:
    """(N, 4, 4) identities: the trajectory of a camera predicted never to move."""
    if num_frames < 1:
        raise ValueError(f"num_frames must be at least 1, got {num_frames}")
    return np.tile(np.eye(4), (int(num_frames), 1, 1))


def _relative_steps(poses: np.ndarray) -> np.ndarray:
    """(N-1, 4, 4) ``T_{t-1}_t = inv(pose[t-1]) @ pose[t]`` of an (N, 4, 4) trajectory."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"a trajectory must be (N, 4, 4), got {poses.shape}")
    return np.linalg.inv(poses[:-1]) @ poses[1:]


def mean_relative_motion(trajectories: Sequence[np.ndarray]) -> np.ndarray:
    """(4, 4) mean consecutive relative pose ``T_{t-1}_t`` over the frames of all trajectories.

    Translation: the arithmetic mean of the steps' translations. Rotation: the rotation
    whose axis-angle vector is the mean of the steps' axis-angle vectors (the steps of a
    driving car turn by a few degrees at most, where this equals the rotation mean).

    Args:
        trajectories: ground-truth (N_i, 4, 4) camera-to-world trajectories (the training set).
    """
    import torch

    from savo.geometry import axis_angle_to_matrix, matrix_to_axis_angle

    steps = [_relative_steps(p) for p in trajectories if len(p) >= 2]
    if not steps:
        raise ValueError("need at least one trajectory with two frames")
    rel = np.concatenate(steps)
    rotvec = matrix_to_axis_angle(torch.from_numpy(rel[:, :3, :3])).mean(0)
    out = np.eye(4)
    out[:3, :3] = axis_angle_to_matrix(rotvec).numpy()
    out[:3, 3] = rel[:, :3, 3].mean(0)
    return out


def constant_velocity_trajectory(step: np.ndarray, num_frames: int) -> np.ndarray:
    """(N, 4, 4) trajectory that repeats the relative pose ``step`` (4, 4) every frame."""
    step = np.asarray(step, dtype=np.float64)
    if step.shape != (4, 4):
        raise ValueError(f"step must be (4, 4), got {step.shape}")
    poses = zero_motion_trajectory(num_frames)
    for t in range(1, len(poses)):
        poses[t] = poses[t - 1] @ step
    return poses


def train_mean_depth(depth_maps: Iterable[np.ndarray], min_depth: float = 1e-3) -> float:
    """Mean ground-truth depth (metres) over every valid pixel (``> min_depth``; 0 = sky)
    of the training set's depth maps."""
    total, count = 0.0, 0
    for d in depth_maps:
        d = np.asarray(d, dtype=np.float64)
        valid = np.isfinite(d) & (d > min_depth)
        total += float(d[valid].sum())
        count += int(valid.sum())
    if count == 0:
        raise ValueError("no valid ground-truth pixel in the training depth maps")
    return total / count


def constant_depth_predictions(value: float, shapes: Sequence[tuple[int, int]]) -> list[np.ndarray]:
    """One (H, W) float32 map filled with ``value`` per shape (predictions as *depth*)."""
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"a constant depth must be a positive number, got {value}")
    return [np.full(tuple(s), value, dtype=np.float32) for s in shapes]
