"""Clip augmentation: intrinsics stay consistent with the pixels, one transform per clip."""

import math

import cv2
import numpy as np
import pytest

from data_fixtures import texture
from savo.data.augment import (
    IDENTITY,
    AugmentParams,
    apply_colour,
    plan_geometry,
    rotate_poses,
    sample_augment_params,
    warp_depth,
    warp_image,
)

K_NATIVE = np.array([[300.0, 0.0, 190.0], [0.0, 320.0, 58.0], [0.0, 0.0, 1.0]])  # non-square pixels


def test_zoom_and_crop_match_hand_arithmetic():
    native = texture(100, 300, seed=3)
    K = np.array([[250.0, 0.0, 151.0], [0.0, 240.0, 48.0], [0.0, 0.0, 1.0]])
    p = AugmentParams(zoom=1.25, crop_x=10, crop_y=7)
    plan = plan_geometry(K, (100, 300), (64, 192), p)
    assert plan.resized_hw == (80, 240)
    s = 0.8  # 240 / 300 and 80 / 100
    expected = np.array([[250 * s, 0, (151 + 0.5) * s - 0.5 - 10], [0, 240 * s, (48 + 0.5) * s - 0.5 - 7], [0, 0, 1]])
    np.testing.assert_allclose(plan.K, expected, atol=1e-9)
    by_hand = cv2.resize(native, (240, 80), interpolation=cv2.INTER_AREA)[7:71, 10:202]
    np.testing.assert_array_equal(warp_image(native, plan), by_hand)
    np.testing.assert_array_equal(plan.R_cam, np.eye(3))


def _blob_image(points_px, hw, sigma=2.0):
    h, w = hw
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    img = np.zeros((h, w))
    for u, v in points_px:
        img += np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * sigma**2))
    return np.repeat((np.clip(img, 0, 1) * 255).round().astype(np.uint8)[:, :, None], 3, axis=2)


def _centroid(grey, u, v, r=5):
    u0, v0 = int(round(u)), int(round(v))
    win = grey[v0 - r : v0 + r + 1, u0 - r : u0 + r + 1].astype(np.float64)
    win = np.clip(win - 20, 0, None)
    yy, xx = np.mgrid[v0 - r : v0 + r + 1, u0 - r : u0 + r + 1]
    return (win * xx).sum() / win.sum(), (win * yy).sum() / win.sum()


@pytest.mark.parametrize("angle_deg", [4.0, -5.0, 0.0])
def test_augmented_pixels_are_where_K_projects_the_rotated_camera_points(angle_deg):
    # 3-D points in the native camera; after augmentation the camera is rotated by R_cam about
    # its optical axis, so a point X appears at K_out @ (R_cam X).
    X = np.array([[-1.0, -0.3, 6.0], [1.2, 0.25, 5.0], [0.0, 0.0, 8.0], [-0.6, 0.4, 4.0], [0.9, -0.35, 7.0]])
    uvw = (K_NATIVE @ X.T).T
    px = uvw[:, :2] / uvw[:, 2:]
    native = _blob_image(px, (120, 390), sigma=2.5)
    p = AugmentParams(zoom=1.1, crop_x=9, crop_y=3, angle=math.radians(angle_deg))
    plan = plan_geometry(K_NATIVE, (120, 390), (64, 192), p)
    out = warp_image(native, plan)[:, :, 0]
    Xr = (plan.R_cam @ X.T).T
    q = (plan.K @ Xr.T).T
    q = q[:, :2] / q[:, 2:]
    for u, v in q:
        assert 6 <= u < 192 - 6 and 6 <= v < 64 - 6
        cu, cv = _centroid(out, u, v)
        assert cu == pytest.approx(u, abs=0.3) and cv == pytest.approx(v, abs=0.3)
    if angle_deg:
        # the rotation is a camera rotation: without applying it to X the blobs are elsewhere
        q0 = (plan.K @ X.T).T
        q0 = q0[:, :2] / q0[:, 2:]
        assert np.abs(q0 - q).max() > 2.0


def test_depth_follows_geometry_without_interpolation():
    depth = np.repeat(np.arange(1, 391, dtype=np.float32)[None, :] / 10, 120, axis=0)
    p = AugmentParams(zoom=1.1, crop_x=5, crop_y=2, angle=math.radians(5))
    plan = plan_geometry(K_NATIVE, (120, 390), (64, 192), p)
    out = warp_depth(depth, plan)
    assert out.shape == (64, 192) and out.dtype == np.float32
    assert set(np.unique(out)) <= set(np.unique(depth)) | {0.0}
    assert (out == 0).any()  # rotated corners hold no depth
    # the depth pixel at the output principal point is the native one at the native principal point
    cx, cy = plan.K[0, 2], plan.K[1, 2]
    assert out[int(round(cy)), int(round(cx))] == pytest.approx(depth[58, 190], abs=0.15)


def test_colour_jitter_is_one_map_for_the_whole_clip():
    a, b = texture(32, 64, seed=1), texture(32, 64, seed=2)
    p = AugmentParams(brightness=1.15, contrast=0.85, saturation=1.2, hue=0.07)
    out = apply_colour([a, b, a.copy()], p)
    np.testing.assert_array_equal(out[0], out[2])  # same pixels -> same output in any frame
    assert not np.array_equal(out[0], a)
    # saturation and hue leave grey pixels grey
    grey = np.repeat(np.linspace(30, 220, 64, dtype=np.uint8)[None, :, None], 3, axis=2).repeat(8, 0)
    g = apply_colour([grey], AugmentParams(saturation=0.7, hue=0.1))[0].astype(int)
    assert np.abs(g[..., 0] - g[..., 1]).max() <= 1 and np.abs(g[..., 1] - g[..., 2]).max() <= 1
    assert apply_colour([a], IDENTITY)[0] is a


def test_sampling_is_deterministic_and_in_range():
    def draw(seed):
        return sample_augment_params(np.random.default_rng(seed), (64, 192), 5.0, 1.15, 0.2)

    assert draw(7) == draw(7)
    params = [draw(s) for s in range(200)]
    assert len({p.crop_x for p in params}) > 5
    for p in params:
        assert 1.0 <= p.zoom <= 1.15 and abs(p.angle) <= math.radians(5.0) + 1e-12
        zh, zw = round(64 * p.zoom), round(192 * p.zoom)
        assert 0 <= p.crop_x <= zw - 192 and 0 <= p.crop_y <= zh - 64
        for f in (p.brightness, p.contrast, p.saturation):
            assert 0.8 <= f <= 1.2
        assert abs(p.hue) <= 0.1
    off = sample_augment_params(np.random.default_rng(0), (64, 192), 0.0, 1.0, 0.0)
    assert off == IDENTITY


def test_rotated_poses_see_world_points_through_the_rotated_camera():
    rng = np.random.default_rng(0)
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[:, :3, 3] = rng.normal(size=(3, 3))
    c, s = math.cos(0.05), math.sin(0.05)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    new = rotate_poses(poses, R)
    Xw = np.array([1.0, -2.0, 9.0, 1.0])
    for P, Pn in zip(poses, new):
        np.testing.assert_allclose(np.linalg.inv(Pn) @ Xw, np.r_[R @ (np.linalg.inv(P) @ Xw)[:3], 1.0], atol=1e-12)
