"""savo.Odometry: online inference equals the training pipeline run on the same clip."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

import savo
from infer_fixtures import scene_frames, write_folder
from savo.errors import DataError, SavoError


def _clip_reference(ckpt, folder, n):
    """What training sees: the folder dataset's clip (images + flows, first flow zeros) through forward()."""
    from savo.data.folder import ImageFolderDataset
    from savo.train.checkpoint import load_model

    model, cfg = load_model(ckpt, "cpu")
    data = dataclasses.replace(cfg.data, kind="folder", root=str(folder), fx=100.0, augment=False, seq_len=n)
    ds = ImageFolderDataset(data, "train", with_flow=model.use_code, require_predecessor=False)
    item = ds[0]
    assert item["frame_ids"].tolist() == list(range(n))
    with torch.inference_mode():
        out = model(item["images"][None], item["flows"][None] if model.use_code else None)
    return out.depth[0][0, :, 0].numpy(), out.disp[0][0, :, 0].numpy(), out.T[0].double().numpy()


@pytest.mark.parametrize("which", ["tiny_ckpt", "dis_ckpt", "baseline_ckpt"])
def test_stream_matches_training_clip(which, request, tmp_path):
    ckpt = request.getfixturevalue(which)
    frames = scene_frames(5)
    folder = write_folder(tmp_path / "frames", frames)
    depth_ref, disp_ref, T_ref = _clip_reference(ckpt, folder, len(frames))

    vo = savo.Odometry.from_checkpoint(ckpt, device="cpu")
    assert not vo.model.training
    depths = []
    for f in frames:
        depth, pose = vo.step(f)
        assert depth.shape == (64, 96) and depth.dtype == np.float32
        assert pose.shape == (4, 4) and pose.dtype == np.float64
        depths.append(depth)
    np.testing.assert_allclose(np.stack(depths), depth_ref, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(vo.last.disp, disp_ref[-1], rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(vo.relative_poses, T_ref, atol=1e-5)
    # pose[0] = I, pose[t] = pose[t-1] @ T_{t-1}_t
    traj = vo.trajectory
    assert traj.shape == (5, 4, 4)
    np.testing.assert_array_equal(traj[0], np.eye(4))
    for t in range(1, 5):
        np.testing.assert_allclose(traj[t], traj[t - 1] @ T_ref[t - 1], atol=1e-5)


def test_scale_reset_inputs_and_intrinsics(tiny_ckpt, frames):
    from savo.geometry import resize_intrinsics

    K = np.array([[120.0, 0.0, 74.5], [0.0, 118.0, 44.5], [0.0, 0.0, 1.0]])
    vo = savo.Odometry.from_checkpoint(tiny_ckpt, K=K)
    assert vo.intrinsics is None  # the frame size is not known yet
    for f in frames:
        vo.step(f)
    np.testing.assert_allclose(vo.intrinsics, resize_intrinsics(K, (90, 150), (64, 96)))
    traj1, depth1 = vo.trajectory, vo.last.depth

    # Same stream again after reset, as float tensors (3, H, W) and with a scale of 2.5.
    vo.reset()
    assert vo.frames == 0 and vo.trajectory.shape == (0, 4, 4)
    vo.depth_scale = 2.5
    for f in frames:
        vo.step(torch.from_numpy(f).permute(2, 0, 1).float() / 255.0)
    traj2 = vo.trajectory
    np.testing.assert_allclose(vo.last.depth, 2.5 * depth1, rtol=1e-5)
    np.testing.assert_allclose(traj2[:, :3, :3], traj1[:, :3, :3], atol=1e-9)  # rotations are scale-free
    np.testing.assert_allclose(traj2[:, :3, 3], 2.5 * traj1[:, :3, 3], atol=1e-9)

    with pytest.raises(DataError, match="stream started at 150x90"):
        vo.step(np.zeros((80, 150, 3), np.uint8))
    with pytest.raises(SavoError, match="must be"):
        vo.step(np.zeros((4, 5), np.float32)[None])
    with pytest.raises(SavoError, match="NaN"):
        vo.step(np.full((90, 150, 3), np.nan, np.float32))


def test_lstm_window_resets_only_the_lstm(tiny_ckpt, frames):
    from savo.data.flow import to_grey

    carried = savo.Odometry.from_checkpoint(tiny_ckpt)
    windowed = savo.Odometry.from_checkpoint(tiny_ckpt, lstm_window=3)
    a = [carried.process(f) for f in frames]
    b = [windowed.process(f) for f in frames]
    for t in range(3):
        np.testing.assert_array_equal(b[t].code, a[t].code)
        np.testing.assert_array_equal(b[t].depth, a[t].depth)
    assert np.abs(b[3].code - a[3].code).max() > 1e-3
    # Frame 3 of the windowed stream is frame 0 of a fresh LSTM fed the real flow F(I_2, I_3):
    # exactly SequenceModel.encode_frame from a zero state.
    e = windowed
    prev, cur = e.prepare(frames[2]), e.prepare(frames[3])
    with torch.inference_mode():
        flow = e.flow_tensor(to_grey(prev), to_grey(cur))
        _, depths, code, _ = e.model.encode_frame(e.image_tensor(cur), flow, None)
    np.testing.assert_allclose(b[3].code, code[0].numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(b[3].depth, depths[0][0, 0].numpy(), rtol=1e-5)


def test_timings_by_stage(tiny_ckpt, frames):
    vo = savo.Odometry.from_checkpoint(tiny_ckpt)
    for f in frames[:3]:
        vo.step(f)
    ms = vo.median_timings()
    assert set(ms) == {"preprocess", "flow", "encoder", "lstm", "depth", "pose", "geometry", "road", "scale", "fusion", "total"}
    assert ms["encoder"] > 0 and ms["depth"] > 0 and ms["pose"] > 0 and ms["flow"] > 0
    assert ms["geometry"] == 0.0 and ms["road"] == 0.0  # no intrinsics (nor camera height): the steps are the network's
    parts = sum(ms[k] for k in ("preprocess", "flow", "encoder", "lstm", "depth", "pose", "scale", "fusion"))
    assert parts <= ms["total"] * 1.05 + 0.5
    assert len(vo.timings["total"]) == 3 and vo.timings["pose"][0] == 0.0  # no pose for frame 0


def test_missing_and_corrupt_checkpoint(tmp_path):
    with pytest.raises(SavoError, match="no such checkpoint"):
        savo.Odometry.from_checkpoint(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint at all")
    with pytest.raises(SavoError, match="bad.pt"):
        savo.Odometry.from_checkpoint(bad)


def test_read_only_frames_are_accepted_without_warnings(tiny_ckpt):
    # np.asarray(PIL image) is read-only; a user passing it must get the same result, silently.
    import warnings

    import cv2

    ref = savo.Odometry.from_checkpoint(tiny_ckpt, device="cpu")
    # At the network size the frame itself reaches the network (no resize copies it).
    frames = [cv2.resize(f, ref.network_hw[::-1], interpolation=cv2.INTER_AREA) for f in scene_frames(3)]
    expected = [ref.step(f)[0] for f in frames]
    vo = savo.Odometry.from_checkpoint(tiny_ckpt, device="cpu")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for f, want in zip(frames, expected):
            ro = np.array(f)
            ro.flags.writeable = False
            np.testing.assert_array_equal(vo.step(ro)[0], want)


def test_geometric_pose_with_intrinsics_and_network_pose_one_flag_away(tiny_ckpt, frames):
    """With K the steps come from the geometric stage (their source and inliers recorded); the
    network's own chain stays available and is what pose="network" returns; without K the
    geometric engine falls back to the network's pose and says so for every step."""
    K = np.array([[100.0, 0.0, 74.5], [0.0, 100.0, 44.5], [0.0, 0.0, 1.0]])
    geometric = savo.Odometry.from_checkpoint(tiny_ckpt, K=K)
    network = savo.Odometry.from_checkpoint(tiny_ckpt, K=K, pose="network")
    no_K = savo.Odometry.from_checkpoint(tiny_ckpt)
    assert geometric.uses_geometry and not network.uses_geometry and not no_K.uses_geometry
    for f in frames[:4]:
        for vo in (geometric, network, no_K):
            vo.step(f)
    assert geometric.pose_sources[0] == "first"
    assert all(s != "network" for s in geometric.pose_sources[1:])
    assert network.pose_sources[1:] == ["network"] * 3
    assert no_K.pose_sources[1:] == ["fallback:no_intrinsics"] * 3
    np.testing.assert_allclose(geometric.network_trajectory, network.trajectory, atol=1e-6)
    np.testing.assert_allclose(no_K.trajectory, network.trajectory, atol=1e-6)
    for t in range(1, 4):
        np.testing.assert_allclose(geometric.trajectory[t], geometric.trajectory[t - 1] @ geometric.relative_poses[t - 1], atol=1e-9)
    assert geometric.last.pose_source == geometric.pose_sources[-1]
    assert geometric.median_timings()["geometry"] > 0
    with pytest.raises(SavoError, match="pose must be one of geometric, network"):
        savo.Odometry.from_checkpoint(tiny_ckpt, pose="magic")


def test_a_bounded_history_keeps_the_last_frames_and_counts_them_all(tiny_ckpt, frames):
    """history=N (what savo infer uses): memory stays flat over an endless stream; the poses
    are the same, only the last N are kept, and the counts cover every step."""
    full = savo.Odometry.from_checkpoint(tiny_ckpt)
    bounded = savo.Odometry.from_checkpoint(tiny_ckpt, history=3)
    for f in frames:
        full.step(f)
        bounded.step(f)
    assert bounded.frames == full.frames == len(frames) and bounded.last.index == len(frames) - 1
    np.testing.assert_allclose(bounded.trajectory, full.trajectory[-3:], atol=1e-9)
    assert len(bounded.timings["total"]) == 3 and len(full.timings["total"]) == len(frames)
    assert bounded.source_counts == full.source_counts and sum(full.source_counts.values()) == len(frames) - 1
    with pytest.raises(SavoError, match="history must be at least 2 frames"):
        savo.Odometry.from_checkpoint(tiny_ckpt, history=1)


def test_give_geometry_a_core_puts_the_thread_counts_back():
    """savo infer runs the geometric pose with torch on one core fewer and OpenCV on one
    thread, and leaves the process's thread counts as it found them."""
    import os

    import cv2
    import torch

    from savo.infer.engine.threads import give_geometry_a_core

    before = torch.get_num_threads(), cv2.getNumThreads()
    with give_geometry_a_core():
        assert torch.get_num_threads() == max(1, (os.cpu_count() or 2) - 1) and cv2.getNumThreads() == 1
    assert (torch.get_num_threads(), cv2.getNumThreads()) == before
    with give_geometry_a_core(enabled=False):
        assert (torch.get_num_threads(), cv2.getNumThreads()) == before


def test_the_road_flow_gives_the_same_metric_steps_on_either_thread(tiny_ckpt, monkeypatch):
    """With a camera height the road's flow runs on whichever thread is free first (queued on
    the worker behind the pose flow, taken back by the caller's thread when that one is free
    first); the steps must not depend on which: forced onto each thread in turn, the
    trajectories are equal and their lengths come from the road."""
    from concurrent.futures import Future

    from two_view_scenes import CAMERA_HEIGHT, K, pose, render

    frames = [render(pose(z=0.8 * i)) for i in range(5)]

    def run(where: str) -> savo.Odometry:
        vo = savo.Odometry.from_checkpoint(tiny_ckpt, K=K, camera_height=CAMERA_HEIGHT)
        submit = vo._worker.submit

        def routed(fn, *args):
            if getattr(fn, "__name__", "") != "track_road":
                return submit(fn, *args)
            if where == "caller":
                return Future()  # never started: cancel() succeeds and the caller's thread runs it
            future = submit(fn, *args)
            monkeypatch.setattr(future, "cancel", lambda: False)  # the caller waits for the worker's
            return future

        vo._worker.submit = routed
        for f in frames:
            vo.step(f)
        vo.close()
        return vo

    on_worker, on_caller = run("worker"), run("caller")
    np.testing.assert_allclose(on_worker.trajectory, on_caller.trajectory, atol=1e-12)
    assert on_worker.length_counts["road"] == 4 and on_caller.length_counts["road"] == 4
    step = np.linalg.norm(on_worker.relative_poses[:, :3, 3], axis=1)
    np.testing.assert_allclose(step, 0.8, rtol=0.1)  # metres from the road (the world's 0.8 m steps)
    assert on_worker.median_timings()["road"] > 0 and on_caller.median_timings()["road"] > 0
