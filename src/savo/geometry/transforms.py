"""Rotations and rigid transforms: batched, differentiable torch functions.

Conventions (see :mod:`savo.geometry`): Euler angles ``(rx, ry, rz)`` in radians with
``R = Rz(rz) @ Ry(ry) @ Rx(rx)``; 6-DoF pose vectors ``[rx, ry, rz, tx, ty, tz]``; 4x4
homogeneous transforms ``[[R, t], [0, 0, 0, 1]]`` that map points ``p -> R p + t``.

Every function takes any number of leading batch dimensions (``...``), works in float32
and float64, and raises ``ValueError`` naming the expected and the received shape when
its input has the wrong trailing dimensions.
"""

from __future__ import annotations

import torch

from savo.geometry.precision import full_precision
from savo.utils.shapes import check_shape

__all__ = [
    "euler_to_matrix",
    "matrix_to_euler",
    "pose_vec_to_mat",
    "mat_to_pose_vec",
    "invert_pose",
    "compose",
    "relative_pose",
    "axis_angle_to_matrix",
    "matrix_to_axis_angle",
    "rotation_angle",
    "skew",
]


def _check_trailing(x: torch.Tensor, trailing: tuple[int, ...], name: str, func: str) -> None:
    """``x`` is a tensor (TypeError otherwise) of shape ``(..., *trailing)`` (:func:`check_shape`)."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{func}: {name} must be a torch.Tensor, got {type(x).__name__}")
    check_shape(name, x, (..., *trailing), func)


def _small_angle_threshold(dtype: torch.dtype) -> float:
    # Below this angle the Taylor series (to 4th order) is exact to machine precision.
    return 1e-2 if dtype == torch.float64 else 1e-1


def skew(v: torch.Tensor) -> torch.Tensor:
    """(..., 3) vectors -> (..., 3, 3) skew-symmetric matrices with ``skew(v) @ w = v x w``."""
    _check_trailing(v, (3,), "v", "skew")
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack(
        [
            torch.stack([zero, -z, y], -1),
            torch.stack([z, zero, -x], -1),
            torch.stack([-y, x, zero], -1),
        ],
        -2,
    )


def euler_to_matrix(angles: torch.Tensor) -> torch.Tensor:
    """(..., 3) Euler angles ``(rx, ry, rz)`` in radians -> (..., 3, 3) ``Rz @ Ry @ Rx``.

    >>> import math
    >>> euler_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2])).round().abs()  # 90 degrees about z
    tensor([[0., 1., 0.],
            [1., 0., 0.],
            [0., 0., 1.]])
    """
    _check_trailing(angles, (3,), "angles", "euler_to_matrix")
    rx, ry, rz = angles.unbind(-1)
    cx, sx = torch.cos(rx), torch.sin(rx)
    cy, sy = torch.cos(ry), torch.sin(ry)
    cz, sz = torch.cos(rz), torch.sin(rz)
    # Product Rz @ Ry @ Rx written out.
    return torch.stack(
        [
            torch.stack([cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx], -1),
            torch.stack([sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx], -1),
            torch.stack([-sy, cy * sx, cy * cx], -1),
        ],
        -2,
    )


def matrix_to_euler(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations -> (..., 3) Euler angles ``(rx, ry, rz)`` with ``R = Rz Ry Rx``.

    Returns ``ry`` in [-pi/2, pi/2] and ``rx``, ``rz`` in (-pi, pi]; this inverts
    :func:`euler_to_matrix` for angles in those ranges away from gimbal lock
    (``|ry| = pi/2``, where only ``rz - rx`` or ``rz + rx`` is determined; there ``rx``
    is set from the remaining entries and the gradient is not defined).
    """
    _check_trailing(R, (3, 3), "R", "matrix_to_euler")
    cos_ry = torch.sqrt(R[..., 0, 0] ** 2 + R[..., 1, 0] ** 2)
    ry = torch.atan2(-R[..., 2, 0], cos_ry)
    tiny = 1e-12 if R.dtype == torch.float64 else 1e-6
    regular = cos_ry > tiny
    rx_regular = torch.atan2(R[..., 2, 1], R[..., 2, 2])
    rz_regular = torch.atan2(R[..., 1, 0], R[..., 0, 0])
    # Gimbal lock: set rz = 0 and read rx from the upper block.
    rx_lock = torch.atan2(-R[..., 1, 2], R[..., 1, 1])
    rx = torch.where(regular, rx_regular, rx_lock)
    rz = torch.where(regular, rz_regular, torch.zeros_like(rz_regular))
    return torch.stack([rx, ry, rz], -1)


def _homogeneous(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) and (..., 3) -> (..., 4, 4) ``[[R, t], [0, 0, 0, 1]]``."""
    top = torch.cat([R, t.unsqueeze(-1)], -1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], -2)


@full_precision
def pose_vec_to_mat(vec: torch.Tensor) -> torch.Tensor:
    """(..., 6) pose vectors ``[rx, ry, rz, tx, ty, tz]`` -> (..., 4, 4) transforms.

    >>> T = pose_vec_to_mat(torch.tensor([[0.0, 0.0, 0.0, 1.0, 2.0, 3.0]]))
    >>> T.shape, T[0, :3, 3].tolist()
    (torch.Size([1, 4, 4]), [1.0, 2.0, 3.0])
    >>> torch.allclose(mat_to_pose_vec(pose_vec_to_mat(torch.tensor([0.1, -0.2, 0.3, 1.0, 0.0, 2.0]))),
    ...                torch.tensor([0.1, -0.2, 0.3, 1.0, 0.0, 2.0]), atol=1e-6)
    True
    >>> pose_vec_to_mat(torch.zeros(2, 7))
    Traceback (most recent call last):
    ...
    ValueError: pose_vec_to_mat: vec must have shape (..., 6), got (2, 7)
    """
    _check_trailing(vec, (6,), "vec", "pose_vec_to_mat")
    return _homogeneous(euler_to_matrix(vec[..., :3]), vec[..., 3:])


@full_precision
def mat_to_pose_vec(T: torch.Tensor) -> torch.Tensor:
    """(..., 4, 4) or (..., 3, 4) transforms -> (..., 6) pose vectors ``[rx, ry, rz, tx, ty, tz]``."""
    if isinstance(T, torch.Tensor) and T.dim() >= 2 and tuple(T.shape[-2:]) == (3, 4):
        pass
    else:
        _check_trailing(T, (4, 4), "T", "mat_to_pose_vec")
    return torch.cat([matrix_to_euler(T[..., :3, :3]), T[..., :3, 3]], -1)


@full_precision
def invert_pose(T: torch.Tensor) -> torch.Tensor:
    """(..., 4, 4) rigid transforms -> their inverses ``[[R^T, -R^T t], [0, 1]]``."""
    _check_trailing(T, (4, 4), "T", "invert_pose")
    Rt = T[..., :3, :3].transpose(-1, -2)
    t = T[..., :3, 3:]
    return _homogeneous(Rt, -(Rt @ t).squeeze(-1))


@full_precision
def compose(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``a @ b`` for (..., 4, 4) transforms: apply ``b`` first, then ``a`` (batch dims broadcast)."""
    _check_trailing(a, (4, 4), "a", "compose")
    _check_trailing(b, (4, 4), "b", "compose")
    return a @ b


@full_precision
def relative_pose(pose_s: torch.Tensor, pose_t: torch.Tensor) -> torch.Tensor:
    """``T_s_t = inv(pose_s) @ pose_t``: maps points of camera t into camera s.

    ``pose_s`` and ``pose_t`` are (..., 4, 4) camera-to-world transforms (KITTI poses).
    """
    _check_trailing(pose_s, (4, 4), "pose_s", "relative_pose")
    _check_trailing(pose_t, (4, 4), "pose_t", "relative_pose")
    return invert_pose(pose_s) @ pose_t


@full_precision
def axis_angle_to_matrix(axis_angle: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors (unit axis times angle, radians) -> (..., 3, 3) (Rodrigues).

    ``R = I + A K + B K^2`` with ``K = skew(v)``, ``A = sin(a)/a``, ``B = (1 - cos(a))/a^2``;
    near zero both factors come from their Taylor series, so values and gradients stay
    finite at ``v = 0``.
    """
    _check_trailing(axis_angle, (3,), "axis_angle", "axis_angle_to_matrix")
    theta2 = (axis_angle**2).sum(-1)
    small = theta2 < _small_angle_threshold(axis_angle.dtype) ** 2
    # Keep the untaken branch finite so torch.where does not leak NaN gradients.
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta = torch.sqrt(theta2_safe)
    a_exact = torch.sin(theta) / theta
    b_exact = (1.0 - torch.cos(theta)) / theta2_safe
    a_taylor = 1.0 - theta2 / 6.0 + theta2**2 / 120.0
    b_taylor = 0.5 - theta2 / 24.0 + theta2**2 / 720.0
    a = torch.where(small, a_taylor, a_exact)[..., None, None]
    b = torch.where(small, b_taylor, b_exact)[..., None, None]
    K = skew(axis_angle)
    eye = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device)
    return eye + a * K + b * (K @ K)


def _sin_cos_angle(R: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(sin-weighted axis w = sin(a) * axis, |w| = sin(a), cos(a)) of (..., 3, 3) rotations."""
    w = 0.5 * torch.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1
    )
    w2 = (w**2).sum(-1)
    nonzero = w2 > 0
    sin_a = torch.where(nonzero, torch.sqrt(torch.where(nonzero, w2, torch.ones_like(w2))), torch.zeros_like(w2))
    cos_a = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    return w, sin_a, cos_a


def rotation_angle(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations -> (...) rotation angle in radians, in [0, pi].

    Uses ``atan2(|w|, (trace - 1) / 2)`` (``w`` the antisymmetric part), which stays
    accurate near 0 and pi where ``acos`` of the trace loses precision; no clamping of
    slightly non-orthonormal input is needed.
    """
    _check_trailing(R, (3, 3), "R", "rotation_angle")
    _, sin_a, cos_a = _sin_cos_angle(R)
    return torch.atan2(sin_a, cos_a)


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations -> (..., 3) rotation vectors (axis times angle in [0, pi]).

    Near 0 the vector is ``w * angle / sin(angle)`` (Taylor series for the factor);
    for angles above 2pi/3 the axis is read from the symmetric part
    ``(R + R^T)/2 - cos(a) I = (1 - cos(a)) axis axis^T``, since ``w`` vanishes at pi.
    """
    _check_trailing(R, (3, 3), "R", "matrix_to_axis_angle")
    w, sin_a, cos_a = _sin_cos_angle(R)
    angle = torch.atan2(sin_a, cos_a)

    # Branch 1 (angle <= 2pi/3): v = w * angle / sin(angle).
    small = angle < _small_angle_threshold(R.dtype)
    sin_safe = torch.where(small, torch.ones_like(sin_a), sin_a)
    factor_exact = angle / sin_safe
    factor_taylor = 1.0 + angle**2 / 6.0 + 7.0 * angle**4 / 360.0
    factor = torch.where(small, factor_taylor, factor_exact)
    v_from_w = w * factor[..., None]

    # Branch 2 (angle > 2pi/3): axis from the largest diagonal of (1 - cos) a a^T.
    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    B = 0.5 * (R + R.transpose(-1, -2)) - cos_a[..., None, None] * eye
    k = torch.diagonal(B, dim1=-2, dim2=-1).argmax(-1)
    col = torch.gather(B, -1, k[..., None, None].expand(*B.shape[:-1], 1)).squeeze(-1)
    col_norm2 = (col**2).sum(-1, keepdim=True)
    col_norm = torch.sqrt(torch.where(col_norm2 > 0, col_norm2, torch.ones_like(col_norm2)))
    axis = col / col_norm
    sign = torch.where((axis * w).sum(-1, keepdim=True) < 0, -1.0, 1.0).to(R.dtype)
    v_from_sym = axis * sign * angle[..., None]

    large = (cos_a < -0.5)[..., None]
    return torch.where(large, v_from_sym, v_from_w)
