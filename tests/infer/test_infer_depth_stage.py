"""savo.infer.engine.depth_stage: the native-size fused depth of the engine on the ray-cast
road-and-wall world (exact depth and poses), its provenance, and savo infer's maps."""

from __future__ import annotations

import json

import numpy as np

import savo
from infer_fixtures import scene_frames, write_folder
from savo.cli.main import main
from savo.geometry.depth_fusion import resize_depth
from savo.infer.engine.depth_stage import DepthStage
from savo.infer.engine.geometric_pose import GeometricPose
from two_view_scenes import CAMERA_HEIGHT, HW, K, depth_of, pose, render

NETWORK_T = np.eye(4)
NETWORK_T[2, 3] = 0.3


def _network(depth: np.ndarray, units: float = 0.05, seed: int = 0) -> np.ndarray:
    """A 'network' depth at 64x192: the truth in other units, times a smooth wrong factor and noise."""
    import cv2

    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    wrong = np.exp(0.25 * np.sin(2 * np.pi * u / w) + 0.4 * (v / h - 0.5) + np.random.default_rng(seed).normal(0, 0.03, (h, w)))
    return cv2.resize((depth * units * wrong).astype(np.float32), (192, 64), interpolation=cv2.INTER_AREA)


def _abs_rel(pred: np.ndarray, truth: np.ndarray, median_scaled: bool = False) -> float:
    p, t = pred.astype(np.float64).ravel(), truth.astype(np.float64).ravel()
    if median_scaled:
        p = p * np.median(t) / np.median(p)
    return float(np.mean(np.abs(p - t) / t))


def _stream(poses, stage: DepthStage, geometry: GeometricPose):
    """(DepthFrame, true depth, the step's length) of each frame, through the geometric stage's
    observe / decide (metric steps from the road) and the depth stage."""
    out = []
    for i, T in enumerate(poses):
        grey = render(T)[..., 0]
        obs, road = geometry.observe(grey), geometry.track_road(grey)
        learned = _network(depth_of(T), seed=i)
        if obs is None:
            out.append((stage.process(learned, None, None), depth_of(T), None))
            continue
        step = geometry.decide(obs, learned, NETWORK_T, road)
        trusted = step.source in ("geometric", "stationary", "rotation")
        frame = stage.process(learned, obs.flows if trusted else None, step.T_prev_new if trusted else None)
        out.append((frame, depth_of(T), float(np.linalg.norm(step.T_prev_new[:3, 3]))))
    return out


def test_fused_depth_is_metric_native_and_beats_the_network():
    geometry = GeometricPose(K, HW, camera_height=CAMERA_HEIGHT)
    stage = DepthStage(geometry.K, HW)
    frames = _stream([pose(z=0.8 * i) for i in range(6)], stage, geometry)
    first = frames[0][0]
    assert first.source == "learned" and first.scale_source == "none" and first.depth.shape == HW
    for frame, truth, length in frames[2:]:
        assert frame.source == "fused" and frame.scale_source == "frame" and frame.coverage > 0.5
        assert frame.depth.shape == HW and np.all(np.isfinite(frame.depth)) and np.all(frame.depth > 0)
        learned = resize_depth(_network(truth), HW)
        assert _abs_rel(learned, truth, median_scaled=True) > 0.1  # the network is wrong: the test can fail
        assert _abs_rel(frame.depth, truth, median_scaled=True) < 0.5 * _abs_rel(learned, truth, median_scaled=True)
        # As written: metres as far as the steps are: the road's metric steps are 2-8 % short
        # on this small render, and a map is no further from metres than its step plus 3 %
        # (measured: 1.5-2 % beyond it; the carried measurements have the earlier steps' scale).
        step_error = abs(length / 0.8 - 1.0)
        assert abs(np.median(frame.depth / truth) - 1.0) < step_error + 0.03
        assert _abs_rel(frame.depth, truth) < 0.1


def test_frames_without_geometry_keep_the_learned_depth_at_the_last_scale():
    geometry = GeometricPose(K, HW, camera_height=CAMERA_HEIGHT)
    stage = DepthStage(geometry.K, HW)
    moving = _stream([pose(z=0.8 * i) for i in range(4)], stage, geometry)
    last = moving[-1][0]
    # A pair the geometric stage declines (its fallback, the network's pose): nothing triangulates.
    learned = _network(depth_of(pose(z=2.4)), seed=9)
    frame = stage.process(learned, None, None)
    assert frame.source == "learned" and frame.scale_source == "last" and frame.coverage == 0.0
    assert frame.scale == last.scale
    np.testing.assert_allclose(frame.depth, resize_depth(learned * np.float32(last.scale), HW), rtol=1e-6)
    # A standstill after it: no parallax, nothing carried (the fallback broke the chain): the same.
    standstill = _stream([pose(z=2.4)] * 3, DepthStage(geometry.K, HW), GeometricPose(K, HW, camera_height=CAMERA_HEIGHT))
    assert [f.source for f, _, _ in standstill] == ["learned"] * 3
    # A resumed stream starts from the scale it is given.
    seeded = DepthStage(geometry.K, HW)
    seeded.seed_scale(last.scale)
    assert seeded.process(learned, None, None).scale_source == "last"


def test_odometry_gives_native_depth_with_its_provenance(tiny_ckpt):
    frames = scene_frames(4)  # 150x90
    Kn = np.array([[100.0, 0.0, 74.5], [0.0, 100.0, 44.5], [0.0, 0.0, 1.0]])
    vo = savo.Odometry.from_checkpoint(tiny_ckpt, K=Kn)
    results = [vo.process(f) for f in frames]
    assert vo.uses_fusion
    for r in results:
        assert r.depth_native.shape == (90, 150) and np.all(np.isfinite(r.depth_native)) and np.all(r.depth_native > 0)
        assert r.depth_source in ("fused", "learned") and 0.0 <= r.depth_coverage <= 1.0
    assert results[0].depth_scale_source == "none" and vo.median_timings()["fusion"] > 0
    np.testing.assert_allclose(vo.native_intrinsics, Kn)
    # Without the intrinsics, or with fuse_depth=False: the network's depth resized, no fusion.
    for kwargs in ({}, {"K": Kn, "fuse_depth": False}):
        plain = savo.Odometry.from_checkpoint(tiny_ckpt, **kwargs)
        r = [plain.process(f) for f in frames][-1]
        assert not plain.uses_fusion and r.depth_source == "learned" and r.depth_scale_source == "none"
        np.testing.assert_allclose(r.depth_native, resize_depth(r.depth, (90, 150)), rtol=1e-6)


def _infer(capsys, *args):
    rc = main(["infer", "--quiet", *map(str, args)])
    out, err = capsys.readouterr()
    return rc, err


def test_savo_infer_writes_native_maps_says_where_they_came_from_and_resumes_their_scale(tiny_ckpt, tmp_path, capsys):
    folder = write_folder(tmp_path / "in", scene_frames(8))
    common = ("--checkpoint", tiny_ckpt, "--input", folder, "--fx", "100", "--save-npy")
    whole = tmp_path / "whole"
    rc, err = _infer(capsys, *common, "--out", whole)
    assert rc == 0, err
    summary = json.loads((whole / "summary.json").read_text())
    depth = summary["depth"]
    assert depth["size"] == [90, 150] and depth["units"].startswith("the trajectory's units, frame by frame")
    assert sum(depth["sources"].values()) == 8 == sum(depth["scale_sources"].values())
    assert depth["frames_without_geometry"] == depth["sources"].get("learned", 0) >= 1  # frame 0 at least
    records = [json.loads(line) for line in (whole / "frames.jsonl").read_text().splitlines()]
    assert records[0]["depth"]["scale_source"] == "none" and depth["frames_rescaled"] == 1
    # (Frame 0 written again with the first scale, exactly: test_infer_cli's test_infer_folder_writes_everything.)
    maps = [np.load(whole / "depth_npy" / f"{i:06d}.npy") for i in range(8)]
    assert all(m.shape == (90, 150) and np.all(np.isfinite(m)) and np.all(m > 0) for m in maps)
    # Stopped after 4 frames and resumed: the resumed frames start from the scale the run had.
    part = tmp_path / "part"
    assert _infer(capsys, *common, "--out", part, "--max-frames", "4")[0] == 0
    assert _infer(capsys, *common, "--out", part, "--resume")[0] == 0
    resumed = [json.loads(line) for line in (part / "frames.jsonl").read_text().splitlines()]
    assert [r["depth"]["scale_source"] for r in resumed[4:]].count("none") == 0


def test_savo_infer_no_depth_fusion_writes_the_network_depth_at_the_native_size(tiny_ckpt, tmp_path, capsys):
    folder = write_folder(tmp_path / "in", scene_frames(4))
    out = tmp_path / "out"
    rc, err = _infer(capsys, "--checkpoint", tiny_ckpt, "--input", folder, "--fx", "100", "--save-npy", "--no-depth-fusion",
                     "--out", out)
    assert rc == 0, err
    depth = json.loads((out / "summary.json").read_text())["depth"]
    assert depth["method"].startswith("learned depth, resized") and depth["sources"] == {"learned": 4}
    Kn = np.array([[100.0, 0.0, 74.5], [0.0, 100.0, 44.5], [0.0, 0.0, 1.0]])
    vo = savo.Odometry.from_checkpoint(tiny_ckpt, K=Kn, fuse_depth=False)
    for i, f in enumerate(scene_frames(4)):
        np.testing.assert_allclose(np.load(out / "depth_npy" / f"{i:06d}.npy"), resize_depth(vo.process(f).depth, (90, 150)), rtol=1e-5)
