"""Trajectory alignment (Umeyama Sim(3)/SE(3), least-squares scale)."""

from __future__ import annotations

import numpy as np
import pytest

from savo.errors import SavoError
from savo.geometry import (
    ALIGNMENT_MODES,
    AlignmentError,
    align_trajectory,
    apply_alignment_to_poses,
    least_squares_scale,
    umeyama_alignment,
)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


@pytest.fixture()
def known_sim3():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(40, 3)) * np.array([10.0, 1.0, 30.0])
    R, t, s = _random_rotation(rng), rng.normal(size=3) * 5, 0.37
    return src, R, t, s


def test_umeyama_recovers_known_sim3(known_sim3):
    src, R0, t0, s0 = known_sim3
    dst = s0 * src @ R0.T + t0
    R, t, s = umeyama_alignment(src, dst, with_scale=True)
    np.testing.assert_allclose(R, R0, atol=1e-9)
    np.testing.assert_allclose(t, t0, atol=1e-9)
    assert abs(s - s0) < 1e-9
    assert abs(np.linalg.det(R) - 1) < 1e-12


def test_umeyama_recovers_known_se3(known_sim3):
    src, R0, t0, _ = known_sim3
    dst = src @ R0.T + t0
    R, t, s = umeyama_alignment(src, dst, with_scale=False)
    np.testing.assert_allclose(R, R0, atol=1e-9)
    np.testing.assert_allclose(t, t0, atol=1e-9)
    assert s == 1.0


def test_umeyama_returns_a_rotation_not_a_reflection():
    # dst is a mirror image of src: the best proper rotation is returned, never det -1.
    rng = np.random.default_rng(1)
    src = rng.normal(size=(30, 3))
    dst = src * np.array([1.0, 1.0, -1.0])
    R, _, s = umeyama_alignment(src, dst, with_scale=True)
    assert abs(np.linalg.det(R) - 1) < 1e-12 and s > 0


def test_umeyama_is_least_squares_under_noise(known_sim3):
    src, R0, t0, s0 = known_sim3
    rng = np.random.default_rng(2)
    dst = s0 * src @ R0.T + t0 + rng.normal(size=src.shape) * 0.05
    R, t, s = umeyama_alignment(src, dst, with_scale=True)
    def cost(R_, t_, s_):
        return ((dst - (s_ * src @ R_.T + t_)) ** 2).sum()

    best = cost(R, t, s)
    assert best <= cost(R0, t0, s0)
    for ds in (0.99, 1.01):  # perturbing the scale (with t re-fitted) costs more
        t_ = dst.mean(0) - s * ds * R @ src.mean(0)
        assert cost(R, t_, s * ds) > best


def test_least_squares_scale_known_answer_and_optimality():
    rng = np.random.default_rng(3)
    pred = rng.normal(size=(20, 3))
    assert abs(least_squares_scale(pred, 2.5 * pred) - 2.5) < 1e-12
    gt = 2.5 * pred + rng.normal(size=pred.shape) * 0.1
    s = least_squares_scale(pred, gt)
    assert np.isclose(s, (gt * pred).sum() / (pred * pred).sum())
    def err(k):
        return ((gt - k * pred) ** 2).sum()

    assert err(s) < err(s * 1.001) and err(s) < err(s * 0.999)


def test_align_trajectory_modes(known_sim3):
    src, R0, t0, s0 = known_sim3
    gt = s0 * src @ R0.T + t0
    full = align_trajectory(src, gt, "7dof")
    np.testing.assert_allclose(full.positions, gt, atol=1e-9)
    aligned, R, t, s = full  # unpacks as (positions, R, t, s)
    assert abs(s - s0) < 1e-9

    rigid = align_trajectory(src, src @ R0.T + t0, "6dof")
    np.testing.assert_allclose(rigid.positions, src @ R0.T + t0, atol=1e-9)
    assert rigid.s == 1.0

    only_scale_7dof = align_trajectory(src, gt, "scale_7dof")
    assert abs(only_scale_7dof.s - s0) < 1e-9
    np.testing.assert_allclose(only_scale_7dof.positions, s0 * src, atol=1e-9)
    np.testing.assert_array_equal(only_scale_7dof.R, np.eye(3))

    ls = align_trajectory(src, 3.0 * src, "scale")
    assert abs(ls.s - 3.0) < 1e-12 and np.allclose(ls.positions, 3.0 * src)

    none = align_trajectory(src, gt, "none")
    np.testing.assert_array_equal(none.positions, src)
    assert set(ALIGNMENT_MODES) == {"none", "scale", "scale_7dof", "6dof", "7dof"}


def test_apply_alignment_to_poses_moves_positions_and_orientations(known_sim3):
    src, R0, t0, s0 = known_sim3
    poses = np.tile(np.eye(4), (len(src), 1, 1))
    poses[:, :3, 3] = src
    moved = apply_alignment_to_poses(poses, R0, t0, s0)
    np.testing.assert_allclose(moved[:, :3, 3], s0 * src @ R0.T + t0, atol=1e-12)
    np.testing.assert_allclose(moved[:, :3, :3], np.broadcast_to(R0, (len(src), 3, 3)), atol=1e-12)


@pytest.mark.parametrize(
    "src, dst, match",
    [
        (np.zeros((2, 3)) + [[0, 0, 0], [1, 0, 0]], np.zeros((2, 3)), "at least 3"),
        (np.ones((5, 3)), np.random.default_rng(0).normal(size=(5, 3)), "src points coincide"),
        (np.random.default_rng(0).normal(size=(5, 3)), np.ones((5, 3)), "dst points coincide"),
        (np.zeros((5, 2)), np.zeros((5, 2)), r"shape \(N, 3\)"),
        (np.random.default_rng(0).normal(size=(5, 3)), np.random.default_rng(0).normal(size=(4, 3)), "has 5 points"),
        (np.full((5, 3), np.nan), np.zeros((5, 3)), "NaN"),
    ],
)
def test_umeyama_errors(src, dst, match):
    with pytest.raises(AlignmentError, match=match):
        umeyama_alignment(src, dst, with_scale=True)


def test_errors_are_value_and_user_errors():
    with pytest.raises(ValueError):
        least_squares_scale(np.zeros((4, 3)), np.ones((4, 3)))
    with pytest.raises(SavoError, match="unknown alignment mode"):
        align_trajectory(np.ones((4, 3)), np.ones((4, 3)), "8dof")
