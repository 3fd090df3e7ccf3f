"""savo.geometry.lens: OpenCV's distortion model and the undistortion of frames, against
OpenCV's own projection and the ray-cast hall rendered through a lens (exact pinhole image)."""

from __future__ import annotations

import numpy as np
import pytest

from calibration_world import intrinsics, path, render
from savo.geometry.lens import (
    check_distortion,
    distort_normalised,
    edge_displacement_px,
    undistort_image,
    undistortion_maps,
)

HW = (160, 400)
K = intrinsics(90.0, HW)
BARREL = np.array([-0.3, 0.08, 0.0005, -0.0003, 0.0])


def test_model_is_opencvs():
    """distort_normalised is cv2.projectPoints' model (radial, tangential, rational)."""
    import cv2

    xy = np.random.default_rng(0).uniform(-0.9, 0.9, (200, 2))
    for d in (BARREL, np.array([-0.3, 0.08, 0.001, 0.002, 0.01, 0.02, 0.0, 0.003])):
        ref, _ = cv2.projectPoints(np.c_[xy, np.ones(len(xy))], np.zeros(3), np.zeros(3), np.eye(3), d)
        np.testing.assert_allclose(distort_normalised(xy, d), ref.reshape(-1, 2), atol=1e-12)
    with pytest.raises(ValueError, match="xy must be"):
        distort_normalised(np.zeros((3, 3)), BARREL)


def test_undistorted_render_is_the_pinhole_render():
    """The hall through a barrel lens, undistorted with the same K: the pinhole camera's image
    (mean grey-level difference a fraction of the distorted frame's, away from a border the
    lens crops)."""
    T = path(1)[0]
    pinhole = render(T, K, HW).astype(np.float64)
    distorted = render(T, K, HW, lens=BARREL)
    fixed = undistort_image(distorted, undistortion_maps(K, BARREL, HW)).astype(np.float64)
    inner = (slice(12, -12), slice(12, -12))
    before = np.abs(distorted[inner] - pinhole[inner]).mean()
    after = np.abs(fixed[inner] - pinhole[inner]).mean()
    assert after < 0.25 * before, (before, after)
    assert 30.0 < edge_displacement_px(K, BARREL, HW) < 60.0  # the corners move by tens of pixels
    assert edge_displacement_px(K, np.zeros(5), HW) == 0.0


def test_a_model_that_folds_the_image_over_is_refused():
    check_distortion(K, BARREL, HW)
    with pytest.raises(ValueError, match="fold"):
        check_distortion(K, [-0.9, 0.0, 0.0, 0.0], HW)
    with pytest.raises(ValueError, match="NaN"):
        check_distortion(K, [np.nan, 0.0, 0.0, 0.0], HW)
