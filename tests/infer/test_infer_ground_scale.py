"""``savo infer --camera-height`` (savo.infer.stream.ground_scale) and the default weights of ``savo infer``.

The plumbing is checked with a stand-in model whose depth is an exact ground plane
``MODEL_HEIGHT`` below the camera and whose motion is a fixed step forward, so the metric
scale is known: ``camera_height / MODEL_HEIGHT``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest
import torch

import savo.infer.stream.run as stream_run
from infer_fixtures import TINY, scene_frames, write_folder
from savo.cli.main import main

NATIVE_HW = (90, 150)
FX = 100.0
MODEL_HEIGHT = 0.37  # model units
STEP = 0.25  # model units forward per frame


def _K_net(cfg) -> np.ndarray:
    from savo.geometry import resize_intrinsics

    h, w = NATIVE_HW
    K = np.array([[FX, 0.0, (w - 1) / 2.0], [0.0, FX, (h - 1) / 2.0], [0.0, 0.0, 1.0]])
    return resize_intrinsics(K, NATIVE_HW, (cfg.data.height, cfg.data.width))


def plane_depth(K: np.ndarray, hw: tuple[int, int], height: float) -> np.ndarray:
    """(h, w) depth of a level ground ``height`` below the camera; the upper half (sky) at 80."""
    h, w = hw
    v = np.arange(h, dtype=np.float64)[:, None].repeat(w, 1)
    ray_y = (v - K[1, 2]) / K[1, 1]
    return np.where(ray_y > 1e-3, height / np.maximum(ray_y, 1e-3), 80.0).clip(max=80.0)


@dataclass
class _State:
    lstm: object = None


class PlaneModel(torch.nn.Module):
    """Stands in for SequenceModel.step: a ground plane in every frame, a step forward each frame."""

    needs_flow = False

    def __init__(self, depth: np.ndarray):
        super().__init__()
        self.register_buffer("plane", torch.as_tensor(depth, dtype=torch.float32)[None, None])

    def step(self, image, flow=None, state=None):
        T = None
        if state is not None:
            T = torch.eye(4)[None].clone()
            T[0, 2, 3] = STEP
        return {"disp": 1.0 / self.plane, "depth": self.plane, "refined_code": None, "pose_vec": None, "T": T}, _State()


@pytest.fixture
def plane_engine(monkeypatch):
    """``savo infer`` runs the PlaneModel (whatever --checkpoint says); returns its depth map."""
    from savo.config import load_config
    from savo.infer.engine.odometry import Odometry

    cfg = load_config("cpu", TINY)
    depth = plane_depth(_K_net(cfg), (cfg.data.height, cfg.data.width), MODEL_HEIGHT)
    monkeypatch.setattr(stream_run, "load_engine", lambda checkpoint, device, **kw: Odometry(PlaneModel(depth), cfg, **kw))
    return depth


def _infer(capsys, *args) -> tuple[int, str, str]:
    rc = main(["infer", "--quiet", *map(str, args)])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture
def plot_labels(monkeypatch) -> list[tuple[str, str]]:
    """The axis labels of every trajectory_top.png savo infer draws (from the figure the
    plotting function returns), in order."""
    from savo.infer.stream import writers

    drawn: list[tuple[str, str]] = []
    original = writers.plot_top_view

    def spy(*args, **kwargs):
        fig = original(*args, **kwargs)
        drawn.append((fig.axes[0].get_xlabel(), fig.axes[0].get_ylabel()))
        return fig

    monkeypatch.setattr(writers, "plot_top_view", spy)
    return drawn


def _record_positions(out) -> np.ndarray:
    """(N, 3) camera positions of frames.jsonl."""
    recs = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    return np.array([[r["pose"][3], r["pose"][7], r["pose"][11]] for r in recs if "frame" in r])


def test_the_unit_labels_follow_the_scale(tmp_path):
    from savo.infer.stream.summary import trajectory_units
    from savo.infer.stream.writers import plot_top_view

    assert trajectory_units(None, 1.0) == "model units" and trajectory_units(None, 2.5) == "model units x 2.5"
    assert trajectory_units(4.46, 1.0) == "m" and trajectory_units(4.46, 2.5) == "m"
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[:, 2, 3] = [0.0, 1.0, 2.0]
    fig = plot_top_view(tmp_path / "top.png", poses, units="m")
    assert (fig.axes[0].get_xlabel(), fig.axes[0].get_ylabel()) == ("x (m)", "z (m)")
    assert (tmp_path / "top.png").stat().st_size > 1000


def test_camera_height_scales_depth_and_trajectory(plane_engine, tiny_ckpt, tmp_path, capsys, plot_labels):
    folder = write_folder(tmp_path / "in", scene_frames(5, NATIVE_HW))
    common = ["--checkpoint", tiny_ckpt, "--input", folder, "--fx", FX, "--save-npy", "--pose", "network"]
    rc, stdout, err = _infer(capsys, *common, "--out", tmp_path / "metric", "--camera-height", 1.65)
    assert rc == 0, err
    scale = 1.65 / MODEL_HEIGHT
    summary = json.loads((tmp_path / "metric" / "summary.json").read_text())
    ground = summary["ground_plane"]
    assert ground["camera_height_m"] == 1.65 and ground["frames"] == ground["frames_fitted"] == 5
    assert ground["scale"] == pytest.approx(scale, rel=1e-5)
    assert ground["model_height"] == pytest.approx(MODEL_HEIGHT, rel=1e-5)
    assert ground["inlier_ratio"] > 0.99 and ground["residual"] < 1e-4 and ground["tilt_deg"] < 0.01
    assert ground["height_spread"] < 1e-6
    assert summary["units"].startswith("metres") and summary["depth_scale"] == pytest.approx(scale, rel=1e-5)
    assert "m (camera height 1.65 m: scale" in stdout
    # The network's pose: frames.jsonl keeps the engine's model units, the files are scaled after.
    assert summary["units_of_records"].startswith("frames.jsonl poses: model units x depth_scale of the engine (1), "
                                                  "before the ground-plane scale"), summary["units_of_records"]
    np.testing.assert_allclose(_record_positions(tmp_path / "metric"), [[0, 0, STEP * i] for i in range(5)], atol=1e-6)
    assert plot_labels == [("x (m)", "z (m)")]

    # The same run without --camera-height: model units; the metric one is exactly `scale` times it.
    rc, stdout, err = _infer(capsys, *common, "--out", tmp_path / "raw")
    assert rc == 0, err
    assert "(model units)" in stdout
    raw = json.loads((tmp_path / "raw" / "summary.json").read_text())
    assert raw["units"].startswith("monocular") and plot_labels[1] == ("x (model units)", "z (model units)")
    assert raw["units_of_records"] == "frames.jsonl poses: model units x depth_scale of the engine (1), as the trajectory files"
    assert "ground_plane" not in raw and raw["depth_scale"] == 1.0
    assert summary["path_length"] == pytest.approx(scale * raw["path_length"], rel=1e-6)
    assert raw["path_length"] == pytest.approx(4 * STEP, rel=1e-6)
    from savo.io.kitti import read_depth_png
    from savo.io.poses import read_kitti_poses

    metric_poses = read_kitti_poses(tmp_path / "metric" / "trajectory_kitti.txt")
    raw_poses = read_kitti_poses(tmp_path / "raw" / "trajectory_kitti.txt")
    np.testing.assert_allclose(metric_poses[:, :3, 3], scale * raw_poses[:, :3, 3], rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(metric_poses[:, :3, :3], raw_poses[:, :3, :3], atol=1e-9)
    from savo.geometry.depth_fusion import resize_depth

    for i in range(5):  # the maps at the native size: the network's, resized bilinearly
        d_metric = np.load(tmp_path / "metric" / "depth_npy" / f"{i:06d}.npy")
        assert d_metric.shape == NATIVE_HW
        np.testing.assert_allclose(d_metric, resize_depth(scale * plane_depth_at(summary), NATIVE_HW), rtol=1e-5)
        np.testing.assert_allclose(read_depth_png(tmp_path / "metric" / "depth" / f"{i:06d}.png"), np.minimum(d_metric, 65535 / 256), atol=0.5 / 256 + 1e-4)
    # Fitting the written metric depth again finds the camera 1.65 m above the ground.
    from savo.geometry.ground_plane import fit_ground_plane
    from savo.io.kitti import intrinsics_from_calib

    K = torch.as_tensor(intrinsics_from_calib(tmp_path / "metric" / "calib.txt"))[None]  # native, as the maps
    refit = fit_ground_plane(torch.as_tensor(d_metric, dtype=torch.float64)[None, None], K)
    # 0.5 %: the bilinear resize of a plane's depth (1 / row) to the native size is not quite a
    # plane (measured 0.35 % low: the chords of a convex curve lie above it).
    assert float(refit.height[0]) == pytest.approx(1.65, rel=5e-3)
    assert not list((tmp_path / "metric").rglob(".*.tmp"))  # the depth spill file is gone


def test_the_geometric_pose_with_a_camera_height_labels_metres(kitti_data, tiny_ckpt, tmp_path, capsys, plot_labels):
    """The default geometric pose with --camera-height on 12 native frames of KITTI seq 07:
    the engine's own steps are metres (their lengths from the road), so frames.jsonl, the
    trajectory files and the plot all say metres, and the path is the ground truth's
    (1.448 m; measured 1.542 m, 10 of the 11 steps from the road, with an untrained
    network: the length is the road's). Bound: 25 %; model units would be 54 times less."""
    import shutil

    from savo.io.poses import read_kitti_poses

    seq = kitti_data / "kitti_odometry" / "sequences" / "07"
    frames = tmp_path / "in"
    frames.mkdir()
    for i in range(12):
        shutil.copy(seq / "image_0" / f"{i:06d}.png", frames)
    out = tmp_path / "out"
    rc, stdout, err = _infer(capsys, "--checkpoint", tiny_ckpt, "--input", frames, "--calib", seq / "calib.txt",
                             "--camera-height", 1.65, "--out", out, "--no-colormap")
    assert rc == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["units"].startswith("metres") and summary["ground_plane"]["frames_fitted"] >= 8, summary["ground_plane"]
    assert summary["units_of_records"].startswith("frames.jsonl poses: metres, as the trajectory files"), summary
    assert plot_labels == [("x (m)", "z (m)")]
    recorded = _record_positions(out)
    np.testing.assert_allclose(read_kitti_poses(out / "trajectory_kitti.txt")[:, :3, 3], recorded, atol=1e-6)
    gt = read_kitti_poses(kitti_data / "kitti_odometry" / "poses" / "07.txt")[:12, :3, 3]
    gt_path = np.linalg.norm(np.diff(gt, axis=0), axis=1).sum()
    assert summary["path_length"] == pytest.approx(np.linalg.norm(np.diff(recorded, axis=0), axis=1).sum(), rel=1e-9)
    assert summary["path_length"] == pytest.approx(gt_path, rel=0.25), (summary["path_length"], gt_path)


def plane_depth_at(summary: dict) -> np.ndarray:
    K = np.asarray(summary["intrinsics_network"])
    return plane_depth(K, tuple(summary["network_size"]), MODEL_HEIGHT).astype(np.float32)


def test_no_ground_in_view_warns_and_stays_in_model_units(monkeypatch, tiny_ckpt, tmp_path, capsys):
    """A wall in front of the camera (constant depth): no ground plane; a warning, unscaled outputs."""
    from savo.config import load_config
    from savo.infer.engine.odometry import Odometry

    cfg = load_config("cpu", TINY)
    wall = np.full((cfg.data.height, cfg.data.width), 5.0)
    monkeypatch.setattr(stream_run, "load_engine", lambda checkpoint, device, **kw: Odometry(PlaneModel(wall), cfg, **kw))
    folder = write_folder(tmp_path / "in", scene_frames(3, NATIVE_HW))
    rc, stdout, err = _infer(capsys, "--checkpoint", tiny_ckpt, "--input", folder, "--fx", FX, "--out", tmp_path / "o", "--camera-height", 1.5, "--pose", "network")
    assert rc == 0, err
    assert "savo: warning: --camera-height: no ground plane found in any of the 3 frames" in err
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["ground_plane"]["scale"] is None and summary["ground_plane"]["frames_fitted"] == 0
    assert summary["depth_scale"] == 1.0 and summary["units"].startswith("monocular")
    assert "(model units)" in stdout
    assert sorted(p.name for p in (tmp_path / "o" / "depth").iterdir()) == [f"{i:06d}.png" for i in range(3)]


def test_camera_height_argument_errors(tiny_ckpt, tmp_path, capsys):
    folder = write_folder(tmp_path / "in", scene_frames(3, NATIVE_HW))
    base = ["--checkpoint", tiny_ckpt, "--input", folder, "--out", tmp_path / "o"]

    def error(*args) -> str:
        rc, _, err = _infer(capsys, *base, *args)
        assert rc == 2 and err.startswith("savo: error: ") and err.count("\n") == 1, err
        return err

    for bad in ("0", "-1.65", "nan", "inf"):
        assert "--camera-height must be a positive number of metres" in error("--fx", FX, "--camera-height", bad)
    # The network's pose fits the ground in the back-projected depth: it needs K (the geometric
    # pose calibrates a camera given without one).
    assert "--camera-height with --pose network needs the camera intrinsics" in error("--camera-height", "1.65", "--pose", "network")
    assert "give --scale or --camera-height, not both" in error("--fx", FX, "--camera-height", "1.65", "--scale", "2")
    assert not (tmp_path / "o").exists()  # nothing written before the arguments are checked


def test_ground_scale_median_and_spill(tmp_path):
    from savo.infer.stream.ground_scale import DepthSpill, GroundScale

    K = np.array([[60.0, 0.0, 47.5], [0.0, 60.0, 31.5], [0.0, 0.0, 1.0]])
    gs = GroundScale(2.0)
    heights = [0.5, 0.55, 0.45, None]  # the last frame: a wall, no ground
    for h in heights:
        depth = np.full((64, 96), 3.0) if h is None else plane_depth(K, (64, 96), h)
        found = gs.add(depth, K)
        assert np.isnan(found) if h is None else found == pytest.approx(h, rel=1e-6)
    result = gs.result()
    assert result["frames"] == 4 and result["frames_fitted"] == 3
    assert result["scale"] == pytest.approx(2.0 / 0.5, rel=1e-6)
    assert result["model_height_p10_p90"][0] < 0.5 < result["model_height_p10_p90"][1]
    with pytest.raises(ValueError, match="camera_height"):
        GroundScale(0.0)

    frames = [np.random.default_rng(i).random((4, 5)).astype(np.float32) for i in range(3)]
    with DepthSpill(tmp_path / "spill") as spill:
        for f in frames:
            spill.write(f)
        back = list(spill.frames())
        assert spill.path.is_file()
    assert not spill.path.exists()
    assert all(np.array_equal(a, b) for a, b in zip(frames, back))


def test_infer_uses_the_default_weights(monkeypatch, tiny_ckpt, tmp_path, capsys):
    import savo.weights

    folder = write_folder(tmp_path / "in", scene_frames(3, NATIVE_HW))
    monkeypatch.setattr(savo.weights, "default_checkpoint", lambda: tiny_ckpt)
    rc, _, err = _infer(capsys, "--input", folder, "--out", tmp_path / "o")
    assert rc == 0, err
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["checkpoint"] == str(tiny_ckpt)


def test_missing_default_weights_is_one_line(monkeypatch, tmp_path, capsys):
    import savo.weights
    from savo.errors import SavoError

    monkeypatch.setattr(savo.weights, "DEFAULT_WEIGHTS", "no_such_weights.pt")
    with pytest.raises(SavoError, match="no_such_weights.pt: the default weights are not installed"):
        savo.weights.default_checkpoint()
    folder = write_folder(tmp_path / "in", scene_frames(2, NATIVE_HW))
    rc, _, err = _infer(capsys, "--input", folder, "--out", tmp_path / "o")
    assert rc == 2 and err.count("\n") == 1
    assert "the default weights are not installed" in err and "--checkpoint CKPT" in err


def test_ground_scale_warns_when_the_scale_is_uncertain(caplog):
    from savo.infer.stream.ground_scale import GroundScale

    K = np.array([[60.0, 0.0, 47.5], [0.0, 60.0, 31.5], [0.0, 0.0, 1.0]])
    gs = GroundScale(1.65)
    for h in (0.3, 0.5, 0.8, None, None, None, None):  # heights all over the place; most frames without ground
        gs.add(np.full((64, 96), 3.0) if h is None else plane_depth(K, (64, 96), h), K)
    with caplog.at_level("WARNING", logger="savo.infer.stream.ground_scale"):
        result = gs.result()
    assert result["frames_fitted"] == 3 and result["scale"] == pytest.approx(1.65 / 0.5, rel=1e-6)
    text = caplog.text
    assert "a ground plane was found in only 3 of 7 frames" in text
    assert "varies by 40 % from frame to frame" in text and "is uncertain" in text
