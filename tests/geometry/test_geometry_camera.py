"""Pinhole camera helpers of savo.geometry.camera."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from savo.geometry import (
    backproject,
    crop_intrinsics,
    pixel_grid,
    project,
    resize_intrinsics,
    scale_intrinsics,
)

K_NP = np.array([[707.09, 0.0, 601.89], [0.0, 707.09, 183.11], [0.0, 0.0, 1.0]])


def _K(b: int = 1, dtype=torch.float64) -> torch.Tensor:
    return torch.as_tensor(K_NP, dtype=dtype).expand(b, 3, 3).clone()


def test_pixel_grid_layout():
    g = pixel_grid(2, 3, dtype=torch.float64)
    assert g.shape == (3, 2, 3)
    assert torch.equal(g[0], torch.tensor([[0.0, 1, 2], [0, 1, 2]], dtype=torch.float64))  # u = column
    assert torch.equal(g[1], torch.tensor([[0.0, 0, 0], [1, 1, 1]], dtype=torch.float64))  # v = row
    assert torch.equal(g[2], torch.ones(2, 3, dtype=torch.float64))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_backproject_project_round_trip(dtype):
    depth = torch.rand(2, 1, 4, 5, dtype=dtype) * 50 + 1
    K = _K(2, dtype)
    pts = backproject(depth, K)
    assert pts.shape == (2, 3, 4, 5)
    assert torch.allclose(pts[:, 2:3], depth)
    pix, z = project(pts, K)
    assert pix.shape == (2, 4, 5, 2) and z.shape == (2, 1, 4, 5)
    grid = pixel_grid(4, 5, dtype=dtype)[:2].permute(1, 2, 0).expand(2, 4, 5, 2)
    assert torch.allclose(pix, grid, atol=1e-3 if dtype == torch.float32 else 1e-9)
    assert torch.allclose(z, depth)


def test_project_known_point():
    pts = torch.tensor([2.0, -1.0, 10.0], dtype=torch.float64).reshape(1, 3, 1, 1)
    pix, z = project(pts, _K())
    fx, cx, cy = K_NP[0, 0], K_NP[0, 2], K_NP[1, 2]
    assert torch.allclose(pix[0, 0, 0], torch.tensor([fx * 0.2 + cx, -fx * 0.1 + cy], dtype=torch.float64))
    assert float(z) == 10.0


def _project_np(K: np.ndarray, X: np.ndarray) -> np.ndarray:
    p = X @ K.T
    return p[:, :2] / p[:, 2:]


@pytest.mark.parametrize("dst_hw", [(128, 416), (185, 613), (740, 2452)])
def test_resize_intrinsics_maps_projections_by_pixel_centre_rule(dst_hw):
    src_hw = (370, 1226)
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(-10, 10, 50), rng.uniform(-2, 2, 50), rng.uniform(3, 60, 50)])
    uv0 = _project_np(K_NP, X)
    K1 = resize_intrinsics(K_NP, src_hw, dst_hw)
    uv1 = _project_np(K1, X)
    sx, sy = dst_hw[1] / src_hw[1], dst_hw[0] / src_hw[0]
    expected = np.column_stack([(uv0[:, 0] + 0.5) * sx - 0.5, (uv0[:, 1] + 0.5) * sy - 0.5])
    np.testing.assert_allclose(uv1, expected, atol=1e-9)
    assert np.isclose(K1[0, 0], K_NP[0, 0] * sx) and np.isclose(K1[1, 1], K_NP[1, 1] * sy)


def test_resize_rule_matches_what_cv2_resize_does_to_an_image():
    # A smooth blob centred at a sub-pixel position: after cv2.resize its centroid must sit
    # where the pixel-centre rule (u + 0.5) * s - 0.5 puts it.
    h0, w0, u0, v0 = 60, 80, 37.3, 21.6
    vv, uu = np.mgrid[0:h0, 0:w0].astype(np.float64)
    img = np.exp(-((uu - u0) ** 2 + (vv - v0) ** 2) / (2 * 3.0**2))
    h1, w1 = 30, 40
    small = cv2.resize(img, (w1, h1), interpolation=cv2.INTER_AREA)
    vs, us = np.mgrid[0:h1, 0:w1].astype(np.float64)
    cu, cv = (small * us).sum() / small.sum(), (small * vs).sum() / small.sum()
    K = np.array([[50.0, 0, u0], [0, 50.0, v0], [0, 0, 1]])  # principal point at the blob
    K1 = resize_intrinsics(K, (h0, w0), (h1, w1))
    assert abs(K1[0, 2] - cu) < 0.02 and abs(K1[1, 2] - cv) < 0.02
    # The naive rule cx * s would be off by a quarter pixel here.
    assert abs(K[0, 2] * w1 / w0 - cu) > 0.2


def test_crop_intrinsics_matches_cropping_an_image():
    rng = np.random.default_rng(1)
    X = np.column_stack([rng.uniform(-5, 5, 20), rng.uniform(-1, 1, 20), rng.uniform(5, 40, 20)])
    uv = _project_np(K_NP, X)
    Kc = crop_intrinsics(K_NP, 100, 30)
    np.testing.assert_allclose(_project_np(Kc, X), uv - np.array([100, 30]), atol=1e-9)
    assert Kc[0, 0] == K_NP[0, 0] and Kc[1, 1] == K_NP[1, 1]


def test_intrinsics_helpers_keep_type_batch_and_leave_input_alone():
    K_before = K_NP.copy()
    for func, args in (
        (scale_intrinsics, (0.5, 0.25)),
        (resize_intrinsics, ((370, 1226), (128, 416))),
        (crop_intrinsics, (10, 20)),
    ):
        out_np = func(K_NP, *args)
        assert isinstance(out_np, np.ndarray) and out_np.shape == (3, 3)
        out_t = func(_K(3, torch.float32), *args)
        assert isinstance(out_t, torch.Tensor) and out_t.shape == (3, 3, 3) and out_t.dtype == torch.float32
        np.testing.assert_allclose(out_t[1].numpy(), out_np, rtol=1e-6, atol=1e-4)
        np.testing.assert_array_equal(out_np[2], [0, 0, 1])
    np.testing.assert_array_equal(K_NP, K_before)
    S = scale_intrinsics(K_NP, 0.5, 0.25)
    np.testing.assert_allclose(S[0], K_NP[0] * 0.5)
    np.testing.assert_allclose(S[1], K_NP[1] * 0.25)


def test_shape_errors():
    with pytest.raises(ValueError, match="depth must have shape"):
        backproject(torch.ones(1, 2, 3, 3), _K())
    with pytest.raises(ValueError, match="K must have shape"):
        backproject(torch.ones(1, 1, 3, 3), torch.eye(3))
    with pytest.raises(ValueError, match="batch size 2"):
        backproject(torch.ones(1, 1, 3, 3), _K(2))
    with pytest.raises(ValueError, match="points must have shape"):
        project(torch.ones(1, 4, 3, 3), _K())
    with pytest.raises(ValueError, match="K must have shape"):
        resize_intrinsics(np.eye(4), (10, 10), (5, 5))
    with pytest.raises(ValueError, match="K must have shape"):
        crop_intrinsics(torch.eye(2), 1, 1)
