"""Ground plane fit of savo.geometry.ground_plane on synthetic planes: known height, noise, outliers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from savo.geometry import euler_to_matrix, resize_intrinsics
from savo.geometry.ground_plane import fit_ground_plane

# KITTI's camera at the CPU preset's network size (64x192).
K_KITTI = np.array([[707.09, 0.0, 601.89], [0.0, 707.09, 183.11], [0.0, 0.0, 1.0]])
HW = (64, 192)
K_NET = resize_intrinsics(K_KITTI, (370, 1226), HW)


def plane_depth(height: float, pitch_deg: float = 0.0, roll_deg: float = 0.0, hw=HW, K=K_NET) -> tuple[np.ndarray, np.ndarray]:
    """(h, w) z-depth of a ground plane ``height`` below a camera pitched/rolled by the angles
    (0 where a ray misses the plane: sky), and the plane's normal in the camera frame."""
    R = euler_to_matrix(torch.tensor([math.radians(pitch_deg), 0.0, math.radians(roll_deg)], dtype=torch.float64)).numpy()
    n = R.T @ np.array([0.0, 1.0, 0.0])  # world "down" seen from the tilted camera
    h, w = hw
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T  # z component 1
    denom = rays @ n
    depth = np.where(denom > 1e-6, height / np.where(denom > 1e-6, denom, 1.0), 0.0)
    return np.where(depth < 1000.0, depth, 0.0), n  # rays near the horizon: no depth, like the sky


def _fit(depths: list[np.ndarray], **kwargs):
    d = torch.as_tensor(np.stack(depths))[:, None]
    K = torch.as_tensor(K_NET).expand(len(depths), 3, 3).clone()
    return fit_ground_plane(d, K, **kwargs)


def test_exact_planes_give_their_height_and_normal():
    cases = [(1.65, 0.0, 0.0), (1.2, 3.0, -2.0), (0.4, -5.0, 4.0), (30.0, 1.0, 1.0)]
    depths, normals = zip(*(plane_depth(*c) for c in cases))
    fit = _fit(list(depths))
    assert fit.valid.all()
    for i, (height, _, _) in enumerate(cases):
        assert float(fit.height[i]) == pytest.approx(height, rel=1e-6)
        assert np.allclose(fit.normal[i].numpy(), normals[i], atol=1e-6)
        assert float(fit.inlier_ratio[i]) == pytest.approx(1.0)
        assert float(fit.residual[i]) < 1e-6
    assert float(fit.tilt_deg[0]) == pytest.approx(0.0, abs=1e-4)
    assert float(fit.tilt_deg[1]) == pytest.approx(math.degrees(math.acos(np.cos(np.radians(3)) * np.cos(np.radians(2)))), abs=1e-3)


def test_height_scales_with_the_depth():
    depth, _ = plane_depth(1.65, 1.0, 0.5)
    fits = _fit([depth, 7.3 * depth])
    assert float(fits.height[1] / fits.height[0]) == pytest.approx(7.3, rel=1e-9)


def test_noise_and_outliers():
    """2 % depth noise, a wall and a car in the window, 15 % random junk: height within 2 %."""
    rng = np.random.default_rng(0)
    height = 1.65
    depth, n = plane_depth(height, 1.5, -1.0)
    noisy = depth * (1.0 + 0.02 * rng.standard_normal(depth.shape))
    h, w = HW
    # A building wall on the right (a vertical plane x = 4 m: depth = 4 / ray_x).
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    ray_x = (u - K_NET[0, 2]) / K_NET[0, 0]
    wall = (ray_x > 0) & (4.0 / np.where(ray_x > 0, ray_x, 1) < noisy)
    noisy[wall] = 4.0 / ray_x[wall]
    # A car ahead: a fronto-parallel face at 6 m over a block of the lower image.
    noisy[34:50, 70:120] = np.minimum(noisy[34:50, 70:120], 6.0)
    junk = rng.random(depth.shape) < 0.15
    noisy[junk] = rng.uniform(0.5, 80.0, junk.sum())
    noisy[rng.random(depth.shape) < 0.02] = np.nan  # invalid pixels are ignored
    fit = _fit([noisy])
    assert bool(fit.valid[0])
    assert float(fit.height[0]) == pytest.approx(height, rel=0.02)
    angle = math.degrees(math.acos(min(1.0, abs(float(fit.normal[0] @ torch.as_tensor(n))))))
    assert angle < 1.0
    assert 0.3 < float(fit.inlier_ratio[0]) < 0.95
    assert float(fit.residual[0]) < 0.05


def test_a_steep_plane_is_not_ground_and_an_empty_map_has_no_fit():
    """A wall (normal along x) is never taken for the ground; no depth at all: no fit."""
    depth, _ = plane_depth(1.65, 0.0, 60.0)  # "ground" rolled 60 degrees: beyond max_tilt_deg
    empty = np.zeros(HW)
    fit = _fit([depth, empty])
    assert not bool(fit.valid[0]) and not bool(fit.valid[1])
    assert torch.isnan(fit.height).all() and torch.isnan(fit.normal).all()
    assert int(fit.points[1]) == 0
    loose = _fit([depth], max_tilt_deg=70.0)
    assert bool(loose.valid[0]) and float(loose.height[0]) == pytest.approx(1.65, rel=1e-6)


def test_mask_and_determinism():
    rng = np.random.default_rng(1)
    depth, _ = plane_depth(2.0, 2.0)
    depth = depth * (1.0 + 0.05 * rng.standard_normal(depth.shape))
    a, b = _fit([depth], seed=3), _fit([depth], seed=3)
    assert torch.equal(a.height, b.height) and torch.equal(a.normal, b.normal)
    # Masking out every pixel leaves nothing to fit.
    d = torch.as_tensor(depth)[None, None]
    K = torch.as_tensor(K_NET)[None]
    none = fit_ground_plane(d, K, mask=torch.zeros_like(d, dtype=torch.bool))
    assert not bool(none.valid[0])


def test_float32_input_and_shape_errors():
    depth, _ = plane_depth(1.65)
    d32 = torch.as_tensor(depth, dtype=torch.float32)[None, None]
    K = torch.as_tensor(K_NET, dtype=torch.float32)[None]
    fit = fit_ground_plane(d32, K)
    assert fit.height.dtype == torch.float64 and float(fit.height[0]) == pytest.approx(1.65, rel=1e-4)
    with pytest.raises(ValueError, match=r"depth must have shape \(B, 1, H, W\)"):
        fit_ground_plane(d32[0], K)
    with pytest.raises(ValueError, match=r"K must have shape \(1, 3, 3\)"):
        fit_ground_plane(d32, K[0])
    with pytest.raises(ValueError, match="rows must be fractions"):
        fit_ground_plane(d32, K, rows=(0.8, 0.5))
