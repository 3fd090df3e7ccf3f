"""The synthetic world on disk: KITTI layout readable by the project's readers, determinism, reuse."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from savo.io.kitti import intrinsics_from_calib, read_depth_png, read_image, read_odometry_calib, read_times
from savo.io.poses import read_kitti_poses
from savo.synth import make_sequence, render_sequence, render_world, synth_intrinsics

H, W = 32, 96


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    out = tmp_path_factory.mktemp("world")
    summary = render_world(out, sequences=2, frames=3, height=H, width=W, seed=7, progress=False)
    return out, summary


def test_layout_parses_with_project_readers(world):
    out, summary = world
    assert summary.sequences == ["00", "01"] and not summary.reused
    K = synth_intrinsics(H, W)
    for name in ("00", "01"):
        seq = out / "sequences" / name
        calib = read_odometry_calib(seq / "calib.txt")
        assert all(calib[f"P{i}"].shape == (3, 4) for i in range(4))
        np.testing.assert_allclose(intrinsics_from_calib(seq / "calib.txt", "image_2"), K, rtol=1e-9)
        np.testing.assert_allclose(calib["P2"][:, 3], 0.0)  # image_2 is the camera whose poses are given
        assert calib["P3"][0, 3] < 0  # a right stereo camera, KITTI-style
        np.testing.assert_allclose(read_times(seq / "times.txt"), [0.0, 0.1, 0.2])
        poses = read_kitti_poses(out / "poses" / f"{name}.txt")
        assert poses.shape == (3, 4, 4)
        np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-12)
        for i in range(3):
            img = read_image(seq / "image_2" / f"{i:06d}.png")
            assert img.shape == (H, W, 3) and img.dtype == np.uint8
            raw = cv2.imread(str(seq / "depth" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
            assert raw.dtype == np.uint16 and raw.shape == (H, W)
            depth = read_depth_png(seq / "depth" / f"{i:06d}.png")
            assert depth.max() > 1.0 and (depth == 0).any()  # surfaces and sky


def test_frames_are_the_rendered_arrays_in_kitti_encoding(world, tmp_path):
    out, _ = world
    from savo.io.kitti import write_depth_png

    _, rgb, depth = next(render_sequence(make_sequence(7, 0, 3), H, W))
    np.testing.assert_array_equal(read_image(out / "sequences/00/image_2/000000.png"), rgb)
    write_depth_png(tmp_path / "ref.png", depth)  # the project's encoder
    np.testing.assert_array_equal(read_depth_png(out / "sequences/00/depth/000000.png"), read_depth_png(tmp_path / "ref.png"))


def test_written_files_match_the_generator(world):
    out, _ = world
    seq = make_sequence(7, 1, 3)
    np.testing.assert_allclose(read_kitti_poses(out / "poses" / "01.txt"), seq.poses, atol=1e-8)
    info = json.loads((out / "world.json").read_text())
    assert info["complete"] and (info["seed"], info["sequences"], info["frames"], info["height"], info["width"]) == (7, 2, 3, H, W)


def test_same_seed_same_bytes_different_seed_different_world(world, tmp_path):
    out, _ = world
    again = render_world(tmp_path / "again", sequences=2, frames=3, height=H, width=W, seed=7, workers=2, progress=False)
    files = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(again.root) for p in again.root.rglob("*") if p.is_file())
    for f in files:
        assert (out / f).read_bytes() == (again.root / f).read_bytes(), f
    other = render_world(tmp_path / "other", sequences=1, frames=1, height=H, width=W, seed=8, progress=False)
    a = read_image(out / "sequences" / "00" / "image_2" / "000000.png")
    b = read_image(other.root / "sequences" / "00" / "image_2" / "000000.png")
    assert np.abs(a.astype(int) - b.astype(int)).mean() > 10


def test_identical_world_is_reused_and_interrupted_one_rerendered(world, tmp_path):
    out, _ = world
    stamp = (out / "sequences" / "00" / "image_2" / "000000.png").stat().st_mtime_ns
    again = render_world(out, sequences=2, frames=3, height=H, width=W, seed=7, progress=False)
    assert again.reused
    assert (out / "sequences" / "00" / "image_2" / "000000.png").stat().st_mtime_ns == stamp
    # An interrupted render (a frame missing from sequence 01) is resumed: 00 is kept, 01 redone.
    part = render_world(tmp_path / "part", sequences=2, frames=2, height=H, width=W, seed=7, progress=False)
    kept = (part.root / "sequences" / "00" / "image_2" / "000000.png").stat().st_mtime_ns
    (part.root / "sequences" / "01" / "depth" / "000001.png").unlink()
    assert not render_world(part.root, sequences=2, frames=2, height=H, width=W, seed=7, progress=False).reused
    assert (part.root / "sequences" / "01" / "depth" / "000001.png").is_file()
    assert (part.root / "sequences" / "00" / "image_2" / "000000.png").stat().st_mtime_ns == kept
