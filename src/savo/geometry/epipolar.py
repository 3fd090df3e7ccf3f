"""Epipolar geometry of a relative pose: the fundamental matrix and the Sampson distance.

Conventions of :mod:`savo.geometry`: ``T_s_t = [[R, t], [0, 1]]`` maps points of the
target camera into the source camera, ``X_s = R X_t + t``. A scene point seen at pixel
``p_s`` in the source and ``p_t`` in the target (homogeneous ``(u, v, 1)``) satisfies

    p_s^T F p_t = 0,    F = K^-T [t]_x R K^-1,

whatever its depth: the constraint ties the pose to two-view correspondences (an optical
flow) without depth. It fixes the translation only up to scale, so ``t`` is normalised.
"""

from __future__ import annotations

import torch

from savo.geometry.precision import full_precision
from savo.geometry.transforms import skew
from savo.utils.shapes import check_shape

__all__ = ["fundamental_from_pose", "sampson_distance"]


@full_precision
def fundamental_from_pose(T_src_tgt: torch.Tensor, K: torch.Tensor, eps: float = 1e-9) -> torch.Tensor:
    """(B, 4, 4) ``T_s_t`` and (B, 3, 3) intrinsics -> (B, 3, 3) ``F`` with ``p_s^T F p_t = 0``.

    The translation is normalised to unit length (``eps`` keeps a zero one finite).
    """
    dims = check_shape("T_src_tgt", T_src_tgt, ("B", 4, 4), "fundamental_from_pose")
    check_shape("K", K, ("B", 3, 3), "fundamental_from_pose", dims)
    R, t = T_src_tgt[:, :3, :3], T_src_tgt[:, :3, 3]
    t = t / (t.norm(dim=-1, keepdim=True) + eps)
    K_inv = torch.linalg.inv(K)
    return K_inv.transpose(1, 2) @ skew(t) @ R @ K_inv


@full_precision
def sampson_distance(F: torch.Tensor, p_src: torch.Tensor, p_tgt: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """First-order geometric distance (pixels) of correspondences to the epipolar geometry.

    Args:
        F: (B, 3, 3) fundamental matrices, ``p_s^T F p_t = 0``.
        p_src, p_tgt: (B, N, 2) pixel coordinates ``(u, v)`` of matching points.
    Returns:
        (B, N) ``|p_s^T F p_t| / sqrt((F p_t)_1^2 + (F p_t)_2^2 + (F^T p_s)_1^2 + (F^T p_s)_2^2)``.

    >>> T = torch.eye(4)[None]; T[0, 0, 3] = 1.0  # a sideways step: epipolar lines are rows
    >>> K = torch.tensor([[100.0, 0, 50], [0, 100.0, 20], [0, 0, 1]])[None]
    >>> F = fundamental_from_pose(T, K)
    >>> d = sampson_distance(F, torch.tensor([[[30.0, 10.0]]]), torch.tensor([[[20.0, 11.0]]]))
    >>> round(float(d), 4)  # 1 px off the row: 0.5 px for each point
    0.7071
    """
    dims = check_shape("F", F, ("B", 3, 3), "sampson_distance")
    check_shape("p_src", p_src, ("B", "N", 2), "sampson_distance", dims)
    check_shape("p_tgt", p_tgt, ("B", "N", 2), "sampson_distance", dims, context=" like p_src")
    ones = p_src.new_ones(p_src.shape[:-1] + (1,))
    xs, xt = torch.cat([p_src, ones], -1), torch.cat([p_tgt, ones], -1)  # (B, N, 3)
    F_xt = xt @ F.transpose(1, 2)  # rows: F p_t
    Ft_xs = xs @ F  # rows: F^T p_s
    algebraic = (xs * F_xt).sum(-1)
    norm2 = F_xt[..., 0] ** 2 + F_xt[..., 1] ** 2 + Ft_xs[..., 0] ** 2 + Ft_xs[..., 1] ** 2
    return algebraic.abs() / torch.sqrt(norm2 + eps)
