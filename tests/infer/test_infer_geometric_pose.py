"""savo.infer.engine.geometric_pose: the geometric pose stage on rendered scenes and on real KITTI frames."""

import os
from pathlib import Path

import numpy as np
import pytest

import savo
from savo.geometry.two_view import rotation_angle_deg
from savo.infer.engine.geometric_pose import GeometricPose, GeometricPoseSettings
from two_view_scenes import CAMERA_HEIGHT, HW, K, depth_of, pose, render

NETWORK_T = np.eye(4)  # what the network would say: only used where the stage falls back
NETWORK_T[2, 3] = 0.3


def _run(poses, camera_height=None, settings=None, depth_scale=1.0):
    """The stage over renders from ``poses``; the depth given is the true one times ``depth_scale``."""
    stage = GeometricPose(K, HW, settings, camera_height)
    steps = []
    for T in poses:
        grey = render(T)[..., 0]
        obs, road = stage.observe(grey), stage.track_road(grey)
        if obs is not None:
            steps.append(stage.decide(obs, depth_of(T) * depth_scale, NETWORK_T, road))
    return stage, steps


def test_forward_motion_direction_and_length_from_the_depth():
    poses = [pose(z=0.6 * i) for i in range(5)]
    _, steps = _run(poses, depth_scale=2.0)  # a depth network in units twice the metre
    for step in steps:
        assert step.source == "geometric" and step.inliers > 200
        assert rotation_angle_deg(step.T_prev_new[:3, :3]) < 0.1
        t = step.T_prev_new[:3, 3]
        assert np.degrees(np.arccos(t[2] / np.linalg.norm(t))) < 1.0  # straight ahead
        assert np.linalg.norm(t) == pytest.approx(2.0 * 0.6, rel=0.05)  # in the depth's units


def _true_backward_flow(stage, T_prev, T_new):
    """F(new -> prev) of the render on the stage's geometry grid: the rigid flow of the true
    depth and poses (savo.geometry.warp.reproject)."""
    import cv2
    import torch

    from savo.geometry.camera import pixel_grid
    from savo.geometry.warp import reproject

    h, w = stage.geometry_hw
    z = cv2.resize(depth_of(T_new), (w, h), interpolation=cv2.INTER_NEAREST)
    pix, _ = reproject(torch.from_numpy(z).double()[None, None], torch.from_numpy(np.linalg.inv(T_prev) @ T_new)[None],
                       torch.from_numpy(stage.K)[None])
    return (pix[0] - pixel_grid(h, w, dtype=torch.float64)[:2].permute(1, 2, 0)).numpy()


def test_the_near_roads_large_flow_is_read_from_the_last_pairs_start():
    # 1 m a frame: the road's flow grows to about 18 px in the bottom rows; DIS from zero
    # reads it about half as long, from the last pair's flow nearly in full.
    poses = [pose(z=1.0 * i) for i in range(5)]
    stage = GeometricPose(K, HW)
    for T in poses:
        obs = stage.observe(render(T)[..., 0])
    truth = _true_backward_flow(stage, poses[-2], poses[-1])
    prev, new = (stage.shrink(render(T)[..., 0]) for T in poses[-2:])
    from_zero = stage.settings.pair_flow().calc(new, prev, None)
    bottom = slice(stage.geometry_hw[0] - 12, None)
    epe = {name: float(np.linalg.norm(F - truth, axis=-1)[bottom].mean()) for name, F in (("engine", obs.flows[1]), ("zero", from_zero))}
    assert epe["zero"] > 4.0  # the trap is there
    assert epe["engine"] < 0.35 * epe["zero"]


def test_a_stationary_camera_adds_no_motion():
    _, steps = _run([pose(z=1.0)] * 5)
    assert [s.source for s in steps] == ["stationary"] * 4
    for step in steps:
        np.testing.assert_array_equal(step.T_prev_new, np.eye(4))


def test_a_pure_rotation_is_recovered_without_translation():
    yaws = [0.0, 0.8, 1.6, 2.4]
    _, steps = _run([pose(yaw_deg=y) for y in yaws])
    for step in steps:
        assert step.source == "rotation"
        assert rotation_angle_deg(step.T_prev_new[:3, :3]) == pytest.approx(0.8, abs=0.05)
        np.testing.assert_array_equal(step.T_prev_new[:3, 3], 0.0)


def test_camera_height_gives_metric_steps():
    poses = [pose(z=0.8 * i) for i in range(6)]
    stage, steps = _run(poses, camera_height=CAMERA_HEIGHT, depth_scale=0.03)  # depth in arbitrary units
    assert all(s.source == "geometric" for s in steps)
    assert {s.length_source for s in steps} <= {"road", "depth"} and steps[0].length_source == "road"
    lengths = [np.linalg.norm(s.T_prev_new[:3, 3]) for s in steps]
    assert np.mean(lengths) == pytest.approx(0.8, rel=0.05)  # the path length within 5 %
    np.testing.assert_allclose(lengths, 0.8, rtol=0.1)
    assert stage.metric_factor == pytest.approx(1.0 / 0.03, rel=0.05)  # metres per depth unit


def test_a_textureless_frame_falls_back_to_the_network_and_says_why():
    stage = GeometricPose(K, HW)
    stage.observe(render(pose())[..., 0])
    blank = np.full(HW, 128, np.uint8)
    step = stage.decide(stage.observe(blank), np.ones(HW, np.float32), NETWORK_T)
    assert step.source == "fallback:few_points" and step.length_source == "network"
    np.testing.assert_array_equal(step.T_prev_new, NETWORK_T)


def test_a_declined_step_of_a_metric_trajectory_is_in_metres_too():
    """With a camera height, the network's fallback step is scaled by the road's metres per
    depth unit, so a declined pair does not put a model-unit step into a metric trajectory."""
    depth_scale = 0.03  # depth (and the network's translation) in units of 1/0.03 m
    stage, _ = _run([pose(z=0.8 * i) for i in range(4)], camera_height=CAMERA_HEIGHT, depth_scale=depth_scale)
    factor = stage.metric_factor
    assert factor == pytest.approx(1.0 / depth_scale, rel=0.05)
    step = stage.decide(stage.observe(np.full(HW, 128, np.uint8)), np.ones(HW, np.float32), NETWORK_T)
    assert step.source == "fallback:few_points"
    np.testing.assert_allclose(step.T_prev_new[:3, 3], NETWORK_T[:3, 3] * factor)  # 0.3 units -> about 10 m
    np.testing.assert_array_equal(step.T_prev_new[:3, :3], NETWORK_T[:3, :3])


def test_a_rotation_jump_is_declined():
    stage = GeometricPose(K, HW, GeometricPoseSettings(max_rotation_jump_deg=1.0))
    poses = [pose(z=0.0), pose(z=0.5), pose(yaw_deg=3.0, z=1.0)]  # 3 deg in one frame after none
    steps = []
    for T in poses:
        obs = stage.observe(render(T)[..., 0])
        if obs is not None:
            steps.append(stage.decide(obs, depth_of(T), NETWORK_T))
    assert steps[0].source == "geometric" and steps[1].source == "fallback:rotation_jump"


def test_the_engine_records_each_frames_source_and_never_returns_nan(tiny_ckpt):
    frames = [render(pose(z=0.6 * i)) for i in range(4)] + [np.full(HW + (3,), 128, np.uint8)]
    vo = savo.Odometry.from_checkpoint(tiny_ckpt, K=K)
    results = [vo.process(f) for f in frames]
    assert [r.pose_source for r in results[:4]] == ["first", "geometric", "geometric", "geometric"]
    assert results[1].inliers > 200
    assert results[4].pose_source == "fallback:few_points" and results[4].inliers == 0
    assert vo.pose_sources == [r.pose_source for r in results]
    assert np.all(np.isfinite(vo.trajectory))


# ---------------------------------------------------------------------------- real KITTI
def _kitti() -> Path:
    return Path(os.environ.get("SAVO_DATA", Path(__file__).resolve().parents[2].parent / "shared" / "data")) / "kitti_odometry"


def test_rotations_on_a_real_kitti_clip_are_within_a_tenth_of_a_degree():
    root = _kitti()
    seq = root / "sequences" / "07"
    if not (seq / "image_0").is_dir():
        pytest.skip(f"real KITTI frames not found at {seq} (set SAVO_DATA to the shared data folder)")
    from savo.io.kitti import intrinsics_from_calib, read_image
    from savo.io.poses import read_trajectory

    images = sorted((seq / "image_0").glob("*.png"))[:12]
    K07 = np.asarray(intrinsics_from_calib(seq / "calib.txt", "image_0"), dtype=np.float64)
    gt = read_trajectory(root / "poses" / "07.txt").poses[: len(images)]
    stage = GeometricPose(K07, read_image(images[0]).shape[:2])
    errors = []
    for i, path in enumerate(images):
        obs = stage.observe(read_image(path)[..., 0])
        if obs is None:
            continue
        step = stage.decide(obs, np.full((64, 192), 10.0, np.float32), NETWORK_T)
        assert step.source == "geometric"
        truth = np.linalg.inv(gt[i - 1]) @ gt[i]
        errors.append(rotation_angle_deg(step.T_prev_new[:3, :3] @ truth[:3, :3].T))
    assert np.mean(errors) < 0.1 and np.max(errors) < 0.3
