"""savo.geometry.two_view: correspondences from flow, the essential matrix, triangulation, the road plane."""

import numpy as np
import pytest

from savo.geometry.two_view import (
    backproject_points,
    derotated_parallax,
    epipolar_distance,
    essential_pose,
    flow_correspondences,
    plane_homography,
    road_plane,
    rotation_angle_deg,
    triangulate_depth,
)

K = np.array([[300.0, 0.0, 200.0], [0.0, 300.0, 60.0], [0.0, 0.0, 1.0]])


def _rot_y(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def _scene(T_prev_new: np.ndarray, n: int = 400, seed: int = 0):
    """Random points in front of both cameras and their pixels in the previous / new image."""
    rng = np.random.default_rng(seed)
    X_new = np.stack([rng.uniform(-8, 8, n), rng.uniform(-2, 2, n), rng.uniform(5, 40, n)], axis=1)
    X_prev = X_new @ T_prev_new[:3, :3].T + T_prev_new[:3, 3]

    def project(X):
        x = X @ K.T
        return x[:, :2] / x[:, 2:3]

    return project(X_prev), project(X_new), X_prev, X_new


def _pose(yaw_deg: float, t: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = _rot_y(yaw_deg), t
    return T


def test_essential_pose_recovers_rotation_and_direction():
    T = _pose(1.5, (0.1, 0.0, 1.0))
    p_prev, p_new, _, _ = _scene(T)
    fit = essential_pose(p_prev, p_new, K, threshold_px=0.5)
    assert fit is not None and fit.n_inliers == len(p_prev)
    assert rotation_angle_deg(fit.T_prev_new[:3, :3] @ T[:3, :3].T) < 1e-3
    direction = T[:3, 3] / np.linalg.norm(T[:3, 3])
    assert np.linalg.norm(fit.T_prev_new[:3, 3]) == pytest.approx(1.0)
    assert np.degrees(np.arccos(np.clip(fit.T_prev_new[:3, 3] @ direction, -1, 1))) < 0.05  # cheirality: forward, not back


def test_essential_pose_with_outliers_and_too_few_points():
    T = _pose(-0.5, (0.0, 0.0, 1.0))
    p_prev, p_new, _, _ = _scene(T, n=500, seed=1)
    p_new = p_new.copy()
    p_new[:100] += np.random.default_rng(2).uniform(-20, 20, (100, 2))  # a fifth moves on its own
    fit = essential_pose(p_prev, p_new, K)
    assert fit is not None and fit.n_inliers <= 410 and not fit.inliers[:100].all()
    assert rotation_angle_deg(fit.T_prev_new[:3, :3] @ T[:3, :3].T) < 0.01
    assert essential_pose(p_prev[:4], p_new[:4], K) is None
    with pytest.raises(ValueError, match=r"p_new must be \(500, 2\)"):
        essential_pose(p_prev, p_new[:10], K)


def test_triangulation_gives_depths_in_units_of_the_step():
    T = _pose(1.0, (0.2, 0.0, 1.0))
    p_prev, p_new, X_prev, X_new = _scene(T)
    unit = T.copy()
    unit[:3, 3] /= np.linalg.norm(T[:3, 3])
    tri = triangulate_depth(p_prev, p_new, K, unit)
    scale = np.linalg.norm(T[:3, 3])
    np.testing.assert_allclose(tri.depth_new * scale, X_new[:, 2], rtol=1e-6)
    np.testing.assert_allclose(tri.depth_prev * scale, X_prev[:, 2], rtol=1e-6)
    assert np.all(tri.parallax_deg > 0)
    np.testing.assert_allclose(backproject_points(p_new, tri.depth_new * scale, K), X_new, rtol=1e-6, atol=1e-6)
    # a point behind the cameras has no depth
    behind = triangulate_depth(p_new[:1], p_prev[:1], K, unit)
    assert np.isnan(behind.depth_new[0])


def test_derotated_parallax_is_zero_for_a_pure_rotation_only():
    rotation = _pose(2.0, (0.0, 0.0, 0.0))
    p_prev, p_new, _, _ = _scene(rotation)
    assert derotated_parallax(p_prev, p_new, K, rotation).max() < 1e-6
    moving = _pose(2.0, (0.0, 0.0, 1.0))
    p_prev, p_new, _, _ = _scene(moving)
    assert np.median(derotated_parallax(p_prev, p_new, K, moving)) > 1.0


def test_road_plane_finds_the_camera_height_among_outliers():
    rng = np.random.default_rng(0)
    road = np.stack([rng.uniform(-4, 4, 300), np.full(300, 1.65), rng.uniform(4, 30, 300)], axis=1)
    pitch = np.radians(2.0)  # a camera pitched down 2 degrees: the normal tilts, the height stays
    R = np.array([[1, 0, 0], [0, np.cos(pitch), -np.sin(pitch)], [0, np.sin(pitch), np.cos(pitch)]])
    clutter = np.stack([rng.uniform(-4, 4, 100), rng.uniform(-1, 1.2, 100), rng.uniform(4, 30, 100)], axis=1)
    plane = road_plane(np.concatenate([road, clutter]) @ R.T)
    assert plane.height == pytest.approx(1.65, rel=1e-6) and plane.inlier_share == pytest.approx(0.75, abs=0.02)
    np.testing.assert_allclose(plane.normal, R @ [0.0, 1.0, 0.0], atol=1e-9)  # the pitched road's normal
    assert road_plane(clutter[:10]) is None  # too few points
    wall = np.stack([rng.uniform(-4, 4, 200), rng.uniform(-2, 2, 200), np.full(200, 10.0)], axis=1)
    assert road_plane(wall) is None  # no plane below the camera within the tilt limit


def test_plane_homography_maps_the_planes_pixels_between_the_views():
    rng = np.random.default_rng(1)
    normal = np.array([0.0, np.cos(0.05), np.sin(0.05)])  # a road seen by a camera pitched 3 degrees
    X_prev = np.stack([rng.uniform(-3, 3, 50), np.zeros(50), rng.uniform(5, 25, 50)], axis=1)
    X_prev[:, 1] = (1.6 - X_prev[:, 0] * normal[0] - X_prev[:, 2] * normal[2]) / normal[1]  # on normal . X = 1.6
    T_prev_new = np.eye(4)
    T_prev_new[:3, :3] = _rot_y(4.0)
    T_prev_new[:3, 3] = [0.2, -0.05, 0.9]
    T_new_prev = np.linalg.inv(T_prev_new)
    X_new = X_prev @ T_new_prev[:3, :3].T + T_new_prev[:3, 3]
    pixels = lambda X: (X @ K.T)[:, :2] / X[:, 2:]  # noqa: E731
    H = plane_homography(K, T_prev_new, normal, 1.6)
    mapped = np.concatenate([pixels(X_prev), np.ones((50, 1))], axis=1) @ H.T
    np.testing.assert_allclose(mapped[:, :2] / mapped[:, 2:], pixels(X_new), atol=1e-9)
    with pytest.raises(ValueError, match="height must be positive"):
        plane_homography(K, T_prev_new, normal, 0.0)


def test_flow_correspondences_keep_only_consistent_points():
    h, w = 40, 60
    forward = np.zeros((h, w, 2), np.float32)
    forward[..., 0] = 2.0
    backward = -forward.copy()
    backward[:, 30:] = 5.0  # the right half's backward flow disagrees
    p_prev, p_new = flow_correspondences(forward, backward, step=4, max_fb_error=1.0)
    assert len(p_prev) > 0
    np.testing.assert_allclose(p_new - p_prev, [[2.0, 0.0]] * len(p_prev))
    assert p_new[:, 0].max() < 30  # landing in the inconsistent half: dropped
    assert np.all(p_prev % 4 == 2)  # the grid
    with pytest.raises(ValueError, match="two \\(H, W, 2\\) arrays of one size"):
        flow_correspondences(forward, backward[:10])


def test_forward_only_correspondences_keep_every_grid_point_that_lands_inside():
    h, w = 40, 60
    forward = np.zeros((h, w, 2), np.float32)
    forward[..., 0] = 2.0
    forward[:, 40:, 0] = 30.0  # these land outside the 60-pixel-wide image
    p_prev, p_new = flow_correspondences(forward, None, step=4)
    cols = np.arange(2, w, 4)
    assert len(p_prev) == len(np.arange(2, h, 4)) * int((cols < 40).sum())  # no consistency test, only the border
    np.testing.assert_allclose(p_new - p_prev, [[2.0, 0.0]] * len(p_prev))


def test_epipolar_distance_is_zero_on_the_epipolar_line_and_the_offset_off_it():
    T = _pose(2.0, (0.2, -0.05, 1.0))  # a forward step with a turn
    p_prev, p_new, _, _ = _scene(T, n=50, seed=3)
    np.testing.assert_allclose(epipolar_distance(p_prev, p_new, K, T), 0.0, atol=1e-6)  # at any depth
    scaled = T.copy()
    scaled[:3, 3] *= 7.0  # the translation's length does not matter
    np.testing.assert_allclose(epipolar_distance(p_prev, p_new, K, scaled), 0.0, atol=1e-6)
    # A sideways step: the epipolar lines are the rows, so a point 1.5 px up lies 1.5 px off its line.
    side = _pose(0.0, (1.0, 0.0, 0.0))
    p_prev, p_new, _, _ = _scene(side, n=50, seed=4)
    np.testing.assert_allclose(epipolar_distance(p_prev - [0.0, 1.5], p_new, K, side), 1.5, rtol=1e-9)
    np.testing.assert_allclose(epipolar_distance(p_prev + [3.0, 0.0], p_new, K, side), 0.0, atol=1e-9)  # along it
