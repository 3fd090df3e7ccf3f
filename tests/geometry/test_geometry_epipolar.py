"""Epipolar geometry: correspondences of a rigid motion satisfy p_s^T F p_t = 0 at any depth."""

import math

import pytest
import torch

from savo.geometry import euler_to_matrix, fundamental_from_pose, sampson_distance

K = torch.tensor([[110.0, 0.0, 95.5], [0.0, 112.0, 31.5], [0.0, 0.0, 1.0]])


def _pose(rx, ry, rz, t):
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3] = euler_to_matrix(torch.tensor([rx, ry, rz], dtype=torch.float64))
    T[:3, 3] = torch.tensor(t, dtype=torch.float64)
    return T


def _correspondences(T_src_tgt, n=200, seed=0):
    """Pixels of n random points (depths 2-60 m) in the source and target views."""
    g = torch.Generator().manual_seed(seed)
    X_t = torch.stack([torch.rand(n, generator=g) * 20 - 10, torch.rand(n, generator=g) * 6 - 3,
                       2 + 58 * torch.rand(n, generator=g)], 1).double()
    X_s = X_t @ T_src_tgt[:3, :3].T + T_src_tgt[:3, 3]
    Kd = K.double()

    def px(X):
        q = X @ Kd.T
        return q[:, :2] / q[:, 2:]

    return px(X_s).float()[None], px(X_t).float()[None]


def test_true_motion_has_zero_distance_at_every_depth_and_any_scale():
    T = _pose(0.01, -0.03, 0.005, [0.1, -0.02, 0.9])
    p_s, p_t = _correspondences(T)
    d = sampson_distance(fundamental_from_pose(T[None].float(), K[None]), p_s, p_t)
    assert d.shape == (1, 200) and d.max() < 2e-3
    longer = T.clone()
    longer[:3, 3] *= 7.0  # the constraint fixes the direction of the translation only
    d7 = sampson_distance(fundamental_from_pose(longer[None].float(), K[None]), p_s, p_t)
    torch.testing.assert_close(d7, d, atol=1e-4, rtol=0)


@pytest.mark.parametrize("wrong", ["lean", "yaw"])
def test_a_leaning_translation_or_a_wrong_yaw_moves_the_points_off_their_lines(wrong):
    T = _pose(0.0, 0.02, 0.0, [0.0, 0.0, 1.0])
    p_s, p_t = _correspondences(T)
    bad = T.clone()
    if wrong == "lean":
        bad[:3, 3] = torch.tensor([math.sin(math.radians(2)), 0.0, math.cos(math.radians(2))])
    else:
        bad[:3, :3] = euler_to_matrix(torch.tensor([0.0, 0.025, 0.0], dtype=torch.float64))
    good = sampson_distance(fundamental_from_pose(T[None].float(), K[None]), p_s, p_t)
    off = sampson_distance(fundamental_from_pose(bad[None].float(), K[None]), p_s, p_t)
    assert off.mean() > 0.05 and off.mean() > 50 * good.mean()


def test_runs_in_float32_under_bf16_autocast():
    T = _pose(0.0, 0.01, 0.0, [0.05, 0.0, 1.0])
    p_s, p_t = _correspondences(T)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        d = sampson_distance(fundamental_from_pose(T[None].float(), K[None]), p_s, p_t)
    assert d.dtype == torch.float32 and d.max() < 2e-3


def test_shapes_are_checked():
    with pytest.raises(ValueError, match=r"fundamental_from_pose: K must have shape \(1, 3, 3\)"):
        fundamental_from_pose(torch.eye(4)[None], K)
    with pytest.raises(ValueError, match="sampson_distance: p_tgt must have shape"):
        sampson_distance(torch.eye(3)[None], torch.zeros(1, 5, 2), torch.zeros(1, 4, 2))
