"""Geometric targets of one video: what the geometric stage measured, as training targets.

``savo adapt`` (:mod:`savo.infer.geometric_targets`) runs the engine's geometric stage over
the video before training and stores, per frame, in one ``.npz`` file (:func:`save_targets`):

- ``poses`` (N, 4, 4) float64: the camera-to-world chain of the engine's steps (the trajectory's
  units: metres with ``--camera-height``), ``pose[0] = I``;
- ``pose_weight`` (N,) float32: the confidence of the step *into* frame t (``T_{t-1}_t``), 0 for
  frame 0 and for every step the stage did not take itself (``fallback:*``, ``stationary``,
  ``rotation``): ``min(1, inliers / INLIER_REF)`` for a ``geometric`` step;
- ``log_depth`` (N, h, w) float16: the measured log depth (triangulated with the parallax and the
  forward-backward check of :func:`savo.geometry.depth_fusion.fuse_frame`, and carried), NaN where
  none, at the depth stage's working size; ``depth_sigma`` (N, h, w) float16 its standard
  deviation (inf where none);
- ``native_hw`` (2,) the frames' size; ``meta`` a JSON string (checkpoint, input, camera height,
  source counts, ``metres_per_model_unit``: the road's factor from the network's depth to metres).

With ``data.geometry_targets_units=model`` (the default) a dataset divides the depths and the
translations by that factor: the network keeps its own units (one factor for the whole video)
and learns the geometry's shape, its rotations and its scale from frame to frame.

A dataset given ``data.geometry_targets`` (:class:`GeometricTargets`) adds to each clip
(:class:`savo.models.batch.ClipItem`): ``depth_target`` (L, 1, H, W) float32 depth, 0 = none,
and ``depth_weight`` (L, 1, H, W) float32 ``min(1, (SIGMA_REF / sigma)^2)``, both warped with the
clip's augmentation (nearest neighbour, as ``depth_gt``); ``pose_target`` (L, 4, 4) float32
camera-to-world (rotated with the augmentation's camera rotation, as ``poses_gt``) and
``pose_weight`` (L,) float32 (entry k weighs the step from frame k-1 to k; entry 0 is unused).
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from savo.data.augment import AugmentParams, GeometryPlan, rotate_poses, warp_depth
from savo.errors import DataError
from savo.utils.atomic import atomic_write_bytes

__all__ = ["GeometricTargets", "save_targets", "SIGMA_REF", "INLIER_REF", "depth_weight", "TARGET_KEYS"]

#: A measurement of this log-depth standard deviation (or better) has weight 1; the weight falls
#: with the inverse variance beyond it (the triangulation's floor is 0.05, its 4-8 px parallax
#: points are about 0.07: both weight 1; a 1 px parallax point, sigma ~0.3, weighs 0.1).
SIGMA_REF = 0.1
#: A geometric step supported by this many essential-matrix inliers (or more) has weight 1.
INLIER_REF = 200
#: ``data.geometry_targets_units``: ``metres`` (as measured: the trajectory's units) or ``model``
#: (divided by the stream's metres per model unit, the file's ``metres_per_model_unit``).
UNITS = ("model", "metres")
#: The keys a clip of a dataset with targets carries.
TARGET_KEYS = ("depth_target", "depth_weight", "pose_target", "pose_weight")


def depth_weight(sigma: np.ndarray) -> np.ndarray:
    """``min(1, (SIGMA_REF / sigma)^2)``, 0 where sigma is not finite or not positive.

    >>> depth_weight(np.array([0.05, 0.2, np.inf], dtype=np.float32)).tolist()
    [1.0, 0.25, 0.0]
    """
    s = np.asarray(sigma, dtype=np.float32)
    good = np.isfinite(s) & (s > 0)
    w = np.zeros(s.shape, np.float32)
    w[good] = np.minimum(1.0, (SIGMA_REF / s[good]) ** 2)
    return w


def save_targets(path: str | Path, poses: np.ndarray, pose_weight: np.ndarray, log_depth: np.ndarray,
                 depth_sigma: np.ndarray, native_hw: tuple[int, int], meta: dict[str, Any]) -> None:
    """Write the targets file atomically (shapes in the module docstring)."""
    n = len(poses)
    if poses.shape != (n, 4, 4) or pose_weight.shape != (n,) or log_depth.shape[0] != n or depth_sigma.shape != log_depth.shape:
        raise ValueError(f"save_targets: inconsistent shapes {poses.shape}, {pose_weight.shape}, {log_depth.shape}, {depth_sigma.shape}")
    buf = io.BytesIO()
    np.savez_compressed(
        buf, poses=np.asarray(poses, np.float64), pose_weight=np.asarray(pose_weight, np.float32),
        log_depth=np.asarray(log_depth, np.float16), depth_sigma=np.asarray(depth_sigma, np.float16),
        native_hw=np.asarray(native_hw, np.int64), meta=np.asarray(json.dumps(meta)),
    )
    atomic_write_bytes(path, buf.getvalue())


class GeometricTargets:
    """The targets file of one video, read once (:func:`save_targets` writes it)."""

    def __init__(self, path: str | Path, units: str = "metres"):
        self.path = Path(path).expanduser()
        if units not in UNITS:
            raise DataError(self.path, f"geometric targets' units must be one of {', '.join(UNITS)}, got {units!r}")
        try:
            with np.load(self.path, allow_pickle=False) as z:
                self.poses = z["poses"].astype(np.float64)
                self.pose_weight = z["pose_weight"].astype(np.float32)
                self.log_depth = z["log_depth"]
                self.depth_sigma = z["depth_sigma"]
                self.native_hw = tuple(int(v) for v in z["native_hw"])
                self.meta = json.loads(str(z["meta"]))
        except FileNotFoundError:
            raise DataError(self.path, "geometric targets file not found (data.geometry_targets)") from None
        except (OSError, ValueError, KeyError) as e:
            raise DataError(self.path, f"not a geometric targets file ({e})") from None
        self.units = units
        factor = self.meta.get("record", {}).get("metres_per_model_unit")
        #: What the stored depths and translations are divided by (1: as stored).
        self.divisor = float(factor) if units == "model" and factor else 1.0
        n = len(self.poses)
        if self.pose_weight.shape != (n,) or self.log_depth.shape[0] != n or self.depth_sigma.shape != self.log_depth.shape:
            raise DataError(self.path, "geometric targets file with inconsistent array shapes")

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def confident_steps(self) -> int:
        """Steps with a positive pose weight."""
        return int((self.pose_weight > 0).sum())

    def _native(self, fid: int, native_hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """(depth, weight) of frame ``fid`` at the native size, nearest neighbour, 0 = none."""
        import cv2

        ld = self.log_depth[fid].astype(np.float32) - np.float32(np.log(self.divisor))
        w = depth_weight(self.depth_sigma[fid].astype(np.float32))
        good = np.isfinite(ld) & (w > 0)
        d = np.where(good, np.exp(np.where(good, ld, 0.0)), 0.0).astype(np.float32)
        w = np.where(good, w, 0.0).astype(np.float32)
        size = (int(native_hw[1]), int(native_hw[0]))
        return (cv2.resize(d, size, interpolation=cv2.INTER_NEAREST), cv2.resize(w, size, interpolation=cv2.INTER_NEAREST))

    def clip_item(self, ids: list[int], native_hw: tuple[int, int], plan: GeometryPlan, params: AugmentParams,
                  where: str = "") -> dict[str, torch.Tensor]:
        """The target keys of the clip of frames ``ids`` (module docstring), augmented with ``plan``."""
        if ids[-1] >= len(self):
            raise DataError(self.path, f"has targets for {len(self)} frames but frame {ids[-1]} {where} needs one")
        if tuple(native_hw) != self.native_hw:
            raise DataError(self.path, f"targets of {self.native_hw[1]}x{self.native_hw[0]} frames, but the frames are "
                                       f"{native_hw[1]}x{native_hw[0]}")
        depths, weights = [], []
        for fid in ids:
            d, w = self._native(fid, native_hw)
            depths.append(warp_depth(d, plan))
            weights.append(warp_depth(w, plan))
        P = self.poses[ids].copy()
        P[:, :3, 3] /= self.divisor
        if params.angle != 0.0:
            P = rotate_poses(P, plan.R_cam)
        return {
            "depth_target": torch.from_numpy(np.stack(depths)[:, None]),
            "depth_weight": torch.from_numpy(np.stack(weights)[:, None]),
            "pose_target": torch.from_numpy(P.astype(np.float32)),
            "pose_weight": torch.from_numpy(self.pose_weight[ids].astype(np.float32)),
        }
