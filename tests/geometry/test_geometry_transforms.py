"""Rotations and rigid transforms of savo.geometry.transforms."""

from __future__ import annotations

import math

import pytest
import torch

from savo.geometry import (
    axis_angle_to_matrix,
    compose,
    euler_to_matrix,
    invert_pose,
    mat_to_pose_vec,
    matrix_to_axis_angle,
    matrix_to_euler,
    pose_vec_to_mat,
    relative_pose,
    rotation_angle,
)

DTYPES = [torch.float32, torch.float64]
TOL = {torch.float32: 1e-5, torch.float64: 1e-12}


def _random_euler(n: int, dtype: torch.dtype, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    rx = (torch.rand(n, generator=g, dtype=torch.float64) * 2 - 1) * 3.0
    ry = (torch.rand(n, generator=g, dtype=torch.float64) * 2 - 1) * 1.4  # away from gimbal lock
    rz = (torch.rand(n, generator=g, dtype=torch.float64) * 2 - 1) * 3.0
    return torch.stack([rx, ry, rz], -1).to(dtype)


@pytest.mark.parametrize("dtype", DTYPES)
def test_euler_round_trip_and_orthonormal(dtype):
    angles = _random_euler(64, dtype).reshape(4, 16, 3)
    R = euler_to_matrix(angles)
    assert R.shape == (4, 16, 3, 3) and R.dtype == dtype
    eye = torch.eye(3, dtype=dtype)
    assert torch.allclose(R @ R.transpose(-1, -2), eye.expand_as(R), atol=TOL[dtype] * 10)
    assert torch.allclose(torch.linalg.det(R), torch.ones(4, 16, dtype=dtype), atol=TOL[dtype] * 10)
    assert torch.allclose(matrix_to_euler(R), angles, atol=TOL[dtype] * 100)


def test_euler_order_is_rz_ry_rx():
    rx, ry, rz = 0.3, -0.5, 1.1
    def single(i, a):
        return euler_to_matrix(torch.tensor([a if j == i else 0.0 for j in range(3)], dtype=torch.float64))

    expected = single(2, rz) @ single(1, ry) @ single(0, rx)
    got = euler_to_matrix(torch.tensor([rx, ry, rz], dtype=torch.float64))
    assert torch.allclose(got, expected, atol=1e-14)


def test_known_rotations():
    x = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    Rz90 = euler_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64))
    assert torch.allclose(Rz90 @ x, torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64), atol=1e-15)
    # 90 degrees about x maps y to z; about y maps z to x (right-handed).
    Rx90 = euler_to_matrix(torch.tensor([math.pi / 2, 0.0, 0.0], dtype=torch.float64))
    assert torch.allclose(Rx90 @ torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64), torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64), atol=1e-15)
    Ry90 = euler_to_matrix(torch.tensor([0.0, math.pi / 2, 0.0], dtype=torch.float64))
    assert torch.allclose(Ry90 @ torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64), x, atol=1e-15)
    # Axis-angle agrees with Euler for a single-axis rotation.
    assert torch.allclose(axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64)), Rz90, atol=1e-15)


def test_matrix_to_euler_at_gimbal_lock_reproduces_the_rotation():
    angles = torch.tensor([[0.4, math.pi / 2, -0.3], [0.2, -math.pi / 2, 0.7]], dtype=torch.float64)
    R = euler_to_matrix(angles)
    back = euler_to_matrix(matrix_to_euler(R))
    assert torch.allclose(back, R, atol=1e-7)


@pytest.mark.parametrize("dtype", DTYPES)
def test_pose_vec_round_trip_and_layout(dtype):
    vec = torch.cat([_random_euler(10, dtype, seed=1), torch.randn(10, 3, dtype=dtype)], -1)
    T = pose_vec_to_mat(vec)
    assert T.shape == (10, 4, 4)
    assert torch.equal(T[:, 3], torch.tensor([0, 0, 0, 1], dtype=dtype).expand(10, 4))
    assert torch.allclose(T[:, :3, 3], vec[:, 3:])
    assert torch.allclose(T[:, :3, :3], euler_to_matrix(vec[:, :3]))
    assert torch.allclose(mat_to_pose_vec(T), vec, atol=TOL[dtype] * 100)
    assert torch.allclose(mat_to_pose_vec(T[:, :3, :]), vec, atol=TOL[dtype] * 100)


@pytest.mark.parametrize("dtype", DTYPES)
def test_invert_compose_relative(dtype):
    vec_a = torch.cat([_random_euler(5, dtype, 2), torch.randn(5, 3, dtype=dtype)], -1)
    vec_b = torch.cat([_random_euler(5, dtype, 3), torch.randn(5, 3, dtype=dtype)], -1)
    A, B = pose_vec_to_mat(vec_a), pose_vec_to_mat(vec_b)
    eye = torch.eye(4, dtype=dtype).expand(5, 4, 4)
    assert torch.allclose(compose(invert_pose(A), A), eye, atol=TOL[dtype] * 10)
    assert torch.allclose(invert_pose(A), torch.linalg.inv(A), atol=TOL[dtype] * 10)
    assert torch.allclose(compose(A, B), A @ B)
    # T_s_t maps points of camera t into camera s: pose_s @ T_s_t = pose_t.
    T_a_b = relative_pose(A, B)
    assert torch.allclose(A @ T_a_b, B, atol=TOL[dtype] * 10)
    # A point in camera b reaches the same world point directly or via camera a.
    p_b = torch.tensor([[1.0], [-2.0], [5.0], [1.0]], dtype=dtype)
    assert torch.allclose(A @ (T_a_b @ p_b), B @ p_b, atol=TOL[dtype] * 100)


@pytest.mark.parametrize("dtype", DTYPES)
def test_axis_angle_round_trip_including_small_and_near_pi(dtype):
    g = torch.Generator().manual_seed(4)
    axes = torch.nn.functional.normalize(torch.randn(8, 3, generator=g, dtype=torch.float64), dim=-1)
    angles = torch.tensor([0.0, 1e-9, 1e-4, 0.05, 1.0, 2.5, 3.1, math.pi - 1e-6], dtype=torch.float64)
    v = (axes * angles[:, None]).to(dtype)
    R = axis_angle_to_matrix(v)
    eye = torch.eye(3, dtype=dtype).expand(8, 3, 3)
    assert torch.allclose(R @ R.transpose(-1, -2), eye, atol=TOL[dtype] * 10)
    back = matrix_to_axis_angle(R)
    tol = 1e-3 if dtype == torch.float32 else 1e-6  # near pi the axis is ill-conditioned
    assert torch.allclose(back, v, atol=tol)
    assert torch.allclose(axis_angle_to_matrix(back), R, atol=TOL[dtype] * 100)
    assert torch.allclose(rotation_angle(R), angles.to(dtype), atol=TOL[dtype] * 100 if dtype == torch.float64 else 1e-5)


def test_rotation_angle_exactly_pi_and_gradients_finite_near_zero():
    R_pi = euler_to_matrix(torch.tensor([0.0, 0.0, math.pi], dtype=torch.float64))
    assert abs(float(rotation_angle(R_pi)) - math.pi) < 1e-12
    assert torch.allclose(matrix_to_axis_angle(R_pi).abs(), torch.tensor([0.0, 0.0, math.pi], dtype=torch.float64), atol=1e-12)
    v = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    axis_angle_to_matrix(v).sum().backward()
    assert torch.all(torch.isfinite(v.grad))
    v = torch.tensor([1e-8, 0.0, 0.0], dtype=torch.float64, requires_grad=True)
    rotation_angle(axis_angle_to_matrix(v)).backward()
    assert torch.all(torch.isfinite(v.grad))


def test_gradcheck_pose_vec_to_mat_and_axis_angle():
    vec = torch.tensor([0.1, -0.2, 0.3, 1.0, 2.0, -0.5], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(pose_vec_to_mat, (vec,))
    for v in ([0.2, -0.4, 0.1], [1e-3, 2e-3, -1e-3]):
        aa = torch.tensor(v, dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(axis_angle_to_matrix, (aa,))


@pytest.mark.parametrize(
    "func, bad",
    [
        (euler_to_matrix, torch.zeros(4, 2)),
        (matrix_to_euler, torch.zeros(3, 4)),
        (pose_vec_to_mat, torch.zeros(2, 7)),
        (mat_to_pose_vec, torch.zeros(2, 3, 3)),
        (invert_pose, torch.zeros(3, 4)),
        (axis_angle_to_matrix, torch.zeros(5)),
        (matrix_to_axis_angle, torch.zeros(2, 2)),
        (rotation_angle, torch.zeros(4, 4)),
    ],
)
def test_shape_errors_name_expected_and_got(func, bad):
    with pytest.raises(ValueError, match=r"must have shape .*got \("):
        func(bad)
