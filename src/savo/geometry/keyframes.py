"""Keyframe corrections of a chain of relative poses (numpy, float64).

A stretch of consecutive steps ``T_{i-1}_i`` (i = 1..k) between two keyframes can be
measured again as one pair, keyframe to keyframe, with a longer baseline or a finer flow.
:func:`spread_rotation` makes the stretch agree with that pair's rotation: each step gets
an equal share of the correction (its axis carried into the step's own frame), so the
stretch's rotation becomes the measured one exactly while every step keeps its own
translation and length (the scale of the chain is not touched: a standstill stays one).
"""

from __future__ import annotations

import numpy as np

__all__ = ["so3_log", "so3_exp", "chain", "spread_rotation"]


def _check_rotation(name: str, R: np.ndarray) -> np.ndarray:
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"{name} must be a finite (3, 3) rotation, got shape {R.shape}")
    return R


def _check_steps(steps: np.ndarray) -> np.ndarray:
    steps = np.asarray(steps, dtype=np.float64)
    if steps.ndim != 3 or steps.shape[1:] != (4, 4) or len(steps) == 0 or not np.all(np.isfinite(steps)):
        raise ValueError(f"steps must be a finite (k >= 1, 4, 4) stack of transforms, got shape {steps.shape}")
    return steps


def so3_log(R: np.ndarray) -> np.ndarray:
    """(3,) axis times angle (radians) of a (3, 3) rotation (``cv2.Rodrigues``).

    >>> so3_log(so3_exp(np.array([0.0, 0.1, 0.0]))).round(6).tolist()
    [0.0, 0.1, 0.0]
    """
    import cv2

    w, _ = cv2.Rodrigues(_check_rotation("R", R))
    return w.ravel()


def so3_exp(w: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of the (3,) axis-times-angle vector ``w`` (radians)."""
    import cv2

    w = np.asarray(w, dtype=np.float64).reshape(-1)
    if w.shape != (3,) or not np.all(np.isfinite(w)):
        raise ValueError(f"w must be a finite (3,) vector, got {w.tolist()}")
    R, _ = cv2.Rodrigues(w.reshape(3, 1))
    return R


def chain(steps: np.ndarray) -> np.ndarray:
    """(4, 4) product ``T_0_k = T_0_1 @ T_1_2 @ ... @ T_{k-1}_k`` of (k, 4, 4) steps."""
    out = np.eye(4)
    for T in _check_steps(steps):
        out = out @ T
    return out


def spread_rotation(steps: np.ndarray, R_0_k: np.ndarray) -> np.ndarray:
    """The (k, 4, 4) ``steps`` (``T_{i-1}_i``) with their rotations corrected so that their
    product turns by ``R_0_k`` (the first frame's to the last frame's rotation measured
    directly): the correction ``D = R_chain^T R_0_k`` (in the last frame) is split into k
    equal parts ``exp(log(D) / k)``, each applied to one step in that step's frame
    (conjugated by the rotation from it to the last frame), so the product is exactly
    ``R_0_k``; translations (and so lengths) stay those of the steps.

    A straight stretch of two steps that the chain says turned 0.2 deg more (about y) than
    the keyframe pair: each step loses 0.1 deg and keeps its 1 m forward.

    >>> step = np.eye(4); step[:3, :3] = so3_exp([0.0, np.radians(0.1), 0.0]); step[2, 3] = 1.0
    >>> out = spread_rotation(np.stack([step, step]), np.eye(3))
    >>> bool(np.allclose(chain(out)[:3, :3], np.eye(3))), [round(float(np.degrees(so3_log(T[:3, :3])[1])), 6) for T in out]
    (True, [0.0, 0.0])
    >>> out[:, 2, 3].tolist()
    [1.0, 1.0]
    """
    steps = _check_steps(steps)
    R_target = _check_rotation("R_0_k", R_0_k)
    k = len(steps)
    R_chain = chain(steps)[:3, :3]
    X = so3_exp(so3_log(R_chain.T @ R_target) / k)
    # Q_i: rotation from step i's frame to the last frame's (R_{i+1} ... R_k); then
    # R_i Q_i X Q_i^T chained over i telescopes to R_chain X^k = R_target.
    out = steps.copy()
    Q = np.eye(3)
    for i in range(k - 1, -1, -1):
        out[i, :3, :3] = steps[i, :3, :3] @ Q @ X @ Q.T
        Q = steps[i, :3, :3] @ Q
    return out
