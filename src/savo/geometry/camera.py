"""Pinhole camera: pixel grids, back-projection, projection and intrinsics bookkeeping.

Camera frame x right, y down, z forward; pixel ``(u, v)`` = (column, row) with pixel
centres at integer coordinates (``u = 0`` is the centre of the first column), as in
KITTI's projection matrices. A point ``X`` projects to ``(u, v, 1) ~ K X``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from savo.geometry.precision import full_precision
from savo.utils.shapes import check_shape

__all__ = [
    "pixel_grid",
    "backproject",
    "project",
    "scale_intrinsics",
    "resize_intrinsics",
    "crop_intrinsics",
]


def pixel_grid(
    h: int, w: int, device: torch.device | str | None = None, dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """(3, h, w) homogeneous pixel coordinates: ``[0] = u`` (column), ``[1] = v`` (row), ``[2] = 1``.

    >>> pixel_grid(2, 3)[:, 1, 2].tolist()  # row 1, column 2
    [2.0, 1.0, 1.0]
    """
    if h < 1 or w < 1:
        raise ValueError(f"pixel_grid: h and w must be positive, got h={h}, w={w}")
    v, u = torch.meshgrid(
        torch.arange(h, device=device, dtype=dtype),
        torch.arange(w, device=device, dtype=dtype),
        indexing="ij",
    )
    return torch.stack([u, v, torch.ones_like(u)], 0)


def _check_K_batch(K: torch.Tensor, batch: int, func: str) -> None:
    """K is (B, 3, 3) with the image batch's B (its own message names both batch sizes)."""
    check_shape("K", K, ("B", 3, 3), func)
    if K.shape[0] != batch:
        raise ValueError(f"{func}: K has batch size {K.shape[0]} but the image batch has {batch}")


@full_precision
def backproject(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Lift every pixel to a 3-D point in its camera frame.

    Args:
        depth: (B, 1, H, W) z-depth of each pixel (distance along the optical axis).
        K: (B, 3, 3) intrinsics.
    Returns:
        (B, 3, H, W) points ``depth * K^-1 [u, v, 1]^T``.
    """
    check_shape("depth", depth, ("B", 1, "H", "W"), "backproject")
    b, _, h, w = depth.shape
    _check_K_batch(K, b, "backproject")
    grid = pixel_grid(h, w, device=depth.device, dtype=depth.dtype).reshape(3, h * w)
    rays = torch.linalg.inv(K.to(depth.dtype)) @ grid  # (B, 3, H*W), z component 1
    return rays.reshape(b, 3, h, w) * depth


@full_precision
def project(
    points: torch.Tensor, K: torch.Tensor, eps: float = 1e-3
) -> tuple[torch.Tensor, torch.Tensor]:
    """Project camera-frame points to pixels.

    Args:
        points: (B, 3, H, W) points in the camera frame.
        K: (B, 3, 3) intrinsics.
        eps: the depth is clamped to at least ``eps`` before dividing, so points
            behind or on the camera plane give large but finite coordinates.
    Returns:
        ``pix`` (B, H, W, 2) pixel coordinates ``(u, v)`` and ``z`` (B, 1, H, W) the
        points' depth in this camera (unclamped; callers test ``z > eps`` for validity).
    """
    check_shape("points", points, ("B", 3, "H", "W"), "project")
    b, _, h, w = points.shape
    _check_K_batch(K, b, "project")
    cam = (K.to(points.dtype) @ points.reshape(b, 3, h * w)).reshape(b, 3, h, w)
    z = points[:, 2:3]
    denom = cam[:, 2:3].clamp(min=eps)
    pix = (cam[:, :2] / denom).permute(0, 2, 3, 1)
    return pix, z


def _apply_left(K: Any, M: list[list[float]], func: str) -> Any:
    """``M @ K`` for (3, 3) or (..., 3, 3) numpy arrays or torch tensors, keeping the type."""
    if isinstance(K, torch.Tensor):
        if K.dim() < 2 or tuple(K.shape[-2:]) != (3, 3):
            raise ValueError(f"{func}: K must have shape (3, 3) or (B, 3, 3), got {tuple(K.shape)}")
        dtype = K.dtype if K.is_floating_point() else torch.float64
        Kf = K.to(dtype)
        return torch.tensor(M, dtype=dtype, device=K.device) @ Kf
    arr = np.asarray(K)
    if arr.ndim < 2 or arr.shape[-2:] != (3, 3):
        raise ValueError(f"{func}: K must have shape (3, 3) or (B, 3, 3), got {arr.shape}")
    dtype = arr.dtype if np.issubdtype(arr.dtype, np.floating) else np.float64
    return np.asarray(M, dtype=dtype) @ arr.astype(dtype, copy=False)


def scale_intrinsics(K: Any, sx: float, sy: float) -> Any:
    """Scale the first two rows of K by ``sx`` and ``sy`` (fx, skew, cx by sx; fy, cy by sy).

    This is the plain scaling for coordinates that map as ``u' = sx * u``; for resizing
    an image with pixel centres at integer coordinates use :func:`resize_intrinsics`.
    K: (3, 3) or (B, 3, 3), torch or numpy; returns the same type, a new array.
    """
    return _apply_left(K, [[sx, 0.0, 0.0], [0.0, sy, 0.0], [0.0, 0.0, 1.0]], "scale_intrinsics")


def resize_intrinsics(K: Any, src_hw: tuple[int, int], dst_hw: tuple[int, int]) -> Any:
    """Intrinsics of an image resized from ``src_hw = (h0, w0)`` to ``dst_hw = (h1, w1)``.

    Pixel centres map as ``u' = (u + 0.5) * w1/w0 - 0.5`` (what ``cv2.resize`` and
    ``F.interpolate(align_corners=False)`` do), so ``fx' = fx * w1/w0`` and
    ``cx' = (cx + 0.5) * w1/w0 - 0.5``; the same with h for y.
    K: (3, 3) or (B, 3, 3), torch or numpy; returns the same type, a new array.

    >>> K = np.array([[100.0, 0.0, 50.0], [0.0, 100.0, 20.0], [0.0, 0.0, 1.0]])
    >>> resize_intrinsics(K, (40, 100), (20, 50))[:2].tolist()
    [[50.0, 0.0, 24.75], [0.0, 50.0, 9.75]]
    """
    (h0, w0), (h1, w1) = src_hw, dst_hw
    if min(h0, w0, h1, w1) <= 0:
        raise ValueError(f"resize_intrinsics: sizes must be positive, got {src_hw} -> {dst_hw}")
    sx, sy = w1 / w0, h1 / h0
    M = [[sx, 0.0, 0.5 * (sx - 1.0)], [0.0, sy, 0.5 * (sy - 1.0)], [0.0, 0.0, 1.0]]
    return _apply_left(K, M, "resize_intrinsics")


def crop_intrinsics(K: Any, x0: float, y0: float) -> Any:
    """Intrinsics of the crop whose top-left pixel is column ``x0``, row ``y0`` of the original.

    ``cx' = cx - x0``, ``cy' = cy - y0``. K: (3, 3) or (B, 3, 3), torch or numpy;
    returns the same type, a new array.
    """
    return _apply_left(K, [[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]], "crop_intrinsics")
