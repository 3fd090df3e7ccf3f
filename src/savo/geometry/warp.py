"""View synthesis by inverse warping (the photometric-loss warp of Sec. 3 of the paper).

For every target pixel ``p_t`` with depth ``D_t(p_t)`` the source pixel is
``p_s ~ K T_src_tgt D_t(p_t) K^-1 p_t``; the warped image samples the source image
bilinearly at ``p_s``, so ``warped`` is the source frame seen from the target camera.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from savo.geometry.camera import backproject, project
from savo.geometry.precision import full_precision
from savo.utils.shapes import check_shape

__all__ = ["inverse_warp", "warp_depth", "reproject", "MIN_WARP_DEPTH"]

#: Projected points closer than this (in depth units) count as behind the camera.
MIN_WARP_DEPTH = 1e-3

#: Rounding slack (pixels) of the inside test, so that an identity warp keeps its border pixels.
_INSIDE_TOLERANCE = 1e-3

_PADDING_MODES = ("zeros", "border", "reflection")


def _check_warp_inputs(
    src: torch.Tensor, depth_tgt: torch.Tensor, T_src_tgt: torch.Tensor, K: torch.Tensor
) -> None:
    dims = check_shape("src", src, ("B", "C", "H", "W"), "inverse_warp")
    check_shape("depth_tgt", depth_tgt, ("B", 1, "H", "W"), "inverse_warp", dims, context=f" to match src {tuple(src.shape)}")
    check_shape("T_src_tgt", T_src_tgt, ("B", 4, 4), "inverse_warp", dims)
    check_shape("K", K, ("B", 3, 3), "inverse_warp", dims)
    if not src.is_floating_point():
        raise ValueError(f"inverse_warp: src must be a floating-point tensor, got {src.dtype}")


@full_precision
def inverse_warp(
    src: torch.Tensor,
    depth_tgt: torch.Tensor,
    T_src_tgt: torch.Tensor,
    K: torch.Tensor,
    padding_mode: str = "zeros",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Warp the source image into the target view.

    Args:
        src: (B, C, H, W) source image (or any feature map).
        depth_tgt: (B, 1, H, W) depth of the target view, in the units of the translation.
        T_src_tgt: (B, 4, 4) transform that maps target-camera points into the source
            camera (``inv(pose_src) @ pose_tgt`` for camera-to-world poses; for a
            consecutive pair, ``T_{t-1}_t`` warps frame t-1 into frame t).
        K: (B, 3, 3) intrinsics of both views at this resolution.
        padding_mode: ``grid_sample`` padding for samples outside the source image:
            ``"zeros"``, ``"border"`` or ``"reflection"``.
    Returns:
        ``warped`` (B, C, H, W), differentiable w.r.t. ``src``, ``depth_tgt``,
        ``T_src_tgt`` (and ``K``); ``valid`` (B, 1, H, W) float mask without gradient,
        1 where the target depth is positive, the projected point lies in front of the
        source camera (``z > MIN_WARP_DEPTH``) and its pixel centre falls inside
        ``[0, W-1] x [0, H-1]`` (up to 1e-3 pixel of rounding slack).
    Raises:
        ValueError: on inconsistent shapes or an unknown padding mode.

    The identity transform gives the source back, valid everywhere:

    >>> K = torch.tensor([[[50.0, 0.0, 15.5], [0.0, 50.0, 11.5], [0.0, 0.0, 1.0]]])
    >>> src = torch.rand(1, 3, 24, 32)
    >>> warped, valid = inverse_warp(src, torch.full((1, 1, 24, 32), 5.0), torch.eye(4)[None], K)
    >>> torch.allclose(warped, src, atol=1e-4), bool(valid.all())
    (True, True)
    """
    _check_warp_inputs(src, depth_tgt, T_src_tgt, K)
    if padding_mode not in _PADDING_MODES:
        raise ValueError(f"inverse_warp: padding_mode must be one of {_PADDING_MODES}, got {padding_mode!r}")
    warped, valid, _ = _sample_source(src, depth_tgt, T_src_tgt, K, padding_mode)
    return warped, valid


@full_precision
def reproject(depth_tgt: torch.Tensor, T_src_tgt: torch.Tensor, K: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Where each target pixel lands in the source camera: ``p_s ~ K T_src_tgt D_t K^-1 p_t``.

    Args: ``depth_tgt`` (B, 1, H, W), ``T_src_tgt`` (B, 4, 4), ``K`` (B, 3, 3), one dtype.
    Returns: ``pix`` (B, H, W, 2) source pixel coordinates ``(u, v)`` (``pix - p_t`` is the
    rigid flow of the target pixels) and ``z`` (B, 1, H, W) their depth in the source
    camera, unclamped, as :func:`savo.geometry.camera.project` (which divides by at least
    ``MIN_WARP_DEPTH``).
    """
    dims = check_shape("depth_tgt", depth_tgt, ("B", 1, "H", "W"), "reproject")
    check_shape("T_src_tgt", T_src_tgt, ("B", 4, 4), "reproject", dims)
    b, _, h, w = depth_tgt.shape
    points_tgt = backproject(depth_tgt, K)  # (B, 3, H, W) in the target camera
    R = T_src_tgt[:, :3, :3]
    t = T_src_tgt[:, :3, 3:]
    points_src = (R @ points_tgt.reshape(b, 3, h * w) + t).reshape(b, 3, h, w)
    return project(points_src, K, eps=MIN_WARP_DEPTH)  # (B, H, W, 2), (B, 1, H, W)


def _sample_source(
    src: torch.Tensor, depth_tgt: torch.Tensor, T_src_tgt: torch.Tensor, K: torch.Tensor, padding_mode: str
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(warped source, valid mask, z): z (B, 1, H, W) is each target pixel's depth in the
    source camera (unclamped; valid marks z > MIN_WARP_DEPTH), what the source depth should read there."""
    b, _, h, w = src.shape
    dtype = src.dtype
    depth_tgt = depth_tgt.to(dtype)
    T_src_tgt = T_src_tgt.to(dtype)
    K = K.to(dtype)

    pix, z = reproject(depth_tgt, T_src_tgt, K)

    # align_corners=True puts -1 and +1 at the centres of the first and last pixels,
    # matching pixel centres at integer coordinates 0 .. W-1.
    u, v = pix[..., 0], pix[..., 1]
    grid = torch.stack([2.0 * u / max(w - 1, 1) - 1.0, 2.0 * v / max(h - 1, 1) - 1.0], -1)
    warped = F.grid_sample(src, grid, mode="bilinear", padding_mode=padding_mode, align_corners=True)

    with torch.no_grad():
        tol = _INSIDE_TOLERANCE
        inside = (u >= -tol) & (u <= w - 1 + tol) & (v >= -tol) & (v <= h - 1 + tol)
        valid = inside.unsqueeze(1) & (z > MIN_WARP_DEPTH) & (depth_tgt > 0)
        valid = valid.to(dtype)
    return warped, valid, z


@full_precision
def warp_depth(
    depth_src: torch.Tensor, depth_tgt: torch.Tensor, T_src_tgt: torch.Tensor, K: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The two depths a target pixel has in the source camera (geometry consistency,
    Bian et al., NeurIPS 2019).

    Args:
        depth_src: (B, 1, H, W) depth of the source view.
        depth_tgt: (B, 1, H, W) depth of the target view, same units.
        T_src_tgt, K: as :func:`inverse_warp`.
    Returns:
        ``computed`` (B, 1, H, W): the target pixel's point moved into the source camera,
        its z; ``sampled`` (B, 1, H, W): the source depth map read (bilinearly) where that
        point projects; ``valid`` as :func:`inverse_warp`. With consistent depths and
        motion the two agree; both are differentiable w.r.t. the depths and the motion.

    >>> K = torch.tensor([[[50.0, 0.0, 15.5], [0.0, 50.0, 11.5], [0.0, 0.0, 1.0]]])
    >>> T = torch.eye(4)[None].clone(); T[0, 2, 3] = -1.0  # the source camera 1 unit ahead
    >>> computed, sampled, valid = warp_depth(torch.full((1, 1, 24, 32), 4.0), torch.full((1, 1, 24, 32), 5.0), T, K)
    >>> round(float(computed.mean()), 4), round(float(sampled[valid > 0].mean()), 4)
    (4.0, 4.0)
    """
    _check_warp_inputs(depth_src, depth_tgt, T_src_tgt, K)
    check_shape("depth_src", depth_src, ("B", 1, "H", "W"), "warp_depth")
    sampled, valid, z = _sample_source(depth_src, depth_tgt, T_src_tgt, K, "border")
    return z, sampled, valid
