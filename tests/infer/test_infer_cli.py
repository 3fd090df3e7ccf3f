"""``savo infer``: outputs on disk, readable by evo, and one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

import savo
from infer_fixtures import scene_frames, write_folder
from savo.cli.main import main


def _infer(capsys, *args) -> tuple[int, str, str]:
    rc = main(["infer", "--quiet", *map(str, args)])
    out, err = capsys.readouterr()
    return rc, out, err


def test_infer_folder_writes_everything(tiny_ckpt, tmp_path, capsys):
    from savo.io.kitti import intrinsics_from_calib, read_depth_png
    from savo.io.poses import read_kitti_poses, read_trajectory

    frames = scene_frames(6)
    # Natural order: 2.png before 10.png; a non-image file is ignored.
    names = ["1.png", "2.png", "3.jpg", "10.png", "11.png", "20.png"]
    folder = write_folder(tmp_path / "in", frames, names)
    (folder / "notes.txt").write_text("not an image")
    out = tmp_path / "out"
    rc, stdout, err = _infer(
        capsys, "--checkpoint", tiny_ckpt, "--input", folder, "--out", out, "--save-npy", "--fx", "100", "--max-frames", "5"
    )
    assert rc == 0, err
    assert "5 frames" in stdout

    # Same numbers as the engine run directly on the same frames, with the same intrinsics
    # (--fx 100: fy = fx, principal point at the centre of the 150x90 frames).
    K = np.array([[100.0, 0.0, 74.5], [0.0, 100.0, 44.5], [0.0, 0.0, 1.0]])
    vo = savo.Odometry.from_checkpoint(tiny_ckpt, K=K)
    ref_depths = []
    from savo.io.kitti import read_image

    for name in names[:5]:  # what the files hold (3.jpg is lossy)
        ref_depths.append(vo.process(read_image(folder / name)).depth_native)
        if len(ref_depths) == 2:  # frame 0 had no scale yet: savo infer writes it again with frame 1's
            assert vo.last.depth_scale_source == "frame"
            ref_depths[0] = ref_depths[0] * np.float32(vo.last.depth_factor)
    for i in range(5):  # the maps at the native size, the engine's fused ones
        d_png = read_depth_png(out / "depth" / f"{i:06d}.png")
        d_npy = np.load(out / "depth_npy" / f"{i:06d}.npy")
        assert d_png.shape == d_npy.shape == (90, 150)
        np.testing.assert_allclose(d_npy, ref_depths[i], rtol=1e-5)
        np.testing.assert_allclose(d_png, d_npy, atol=0.5 / 256 + 1e-6)
        assert (out / "depth_color" / f"{i:06d}.png").is_file()
    assert not (out / "depth" / "000005.png").exists()

    tum = read_trajectory(out / "trajectory_tum.txt")
    assert tum.format == "tum"
    np.testing.assert_allclose(read_kitti_poses(out / "trajectory_kitti.txt"), vo.trajectory, atol=1e-6)
    np.testing.assert_allclose(tum.poses, vo.trajectory, atol=1e-6)
    np.testing.assert_allclose(tum.timestamps, np.arange(5) / 10.0)  # folders: 10 Hz

    K = intrinsics_from_calib(out / "calib.txt")  # the depth maps' (native) size
    assert K[0, 0] == pytest.approx(100.0) and K[0, 2] == pytest.approx(74.5)
    assert (out / "trajectory_top.png").stat().st_size > 1000

    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 5 and summary["fps"] == 10.0
    assert summary["sources"] == names[:5]
    assert summary["network_size"] == [64, 96] and summary["native_size"] == [90, 150]
    assert set(summary["ms_per_frame"]) >= {"flow", "encoder", "lstm", "depth", "pose", "total", "read", "write"}
    steps = np.diff(vo.trajectory[:, :3, 3], axis=0)
    assert summary["path_length"] == pytest.approx(np.linalg.norm(steps, axis=1).sum())
    assert summary["checkpoint"] == str(tiny_ckpt)
    assert summary["pose"]["mode"] == "geometric" and summary["pose"]["geometric"]
    assert sum(summary["pose"]["sources"].values()) == 4 and "network" not in summary["pose"]["sources"]
    assert not list(out.rglob(".*.tmp"))  # atomic writes leave no temporaries

    # no intrinsics: the self-calibration's warm-up finds no focal length in 5 frames, the
    # geometric pose runs with the stated prior (0.7 w, the centre: summary.json says so);
    # --pose network: the network's steps
    from savo.geometry.self_calibration import prior_intrinsics

    for pose, calib in (("geometric", []), ("network", ["--fx", "100"])):
        rc, _, err = _infer(
            capsys, "--checkpoint", tiny_ckpt, "--input", folder, "--out", tmp_path / pose, *calib,
            "--max-frames", "5", "--pose", pose,
        )
        assert rc == 0, err
        ref = savo.Odometry.from_checkpoint(tiny_ckpt, K=K if calib else prior_intrinsics((90, 150)), pose=pose)
        for name in names[:5]:
            ref.step(read_image(folder / name))
        written = read_kitti_poses(tmp_path / pose / "trajectory_kitti.txt")
        # savo infer's geometric stage takes the warm-up's flows (from zero), the engine run
        # directly computes them from the last pair's (pair_flows): they differ by that start.
        np.testing.assert_allclose(written, ref.trajectory, atol=1e-6 if calib else 2e-3)
        summary = json.loads((tmp_path / pose / "summary.json").read_text())
        counts = summary["pose"]["sources"]
        if pose == "network":
            assert counts == {"network": 4} and summary["intrinsics"]["source"] == "given"
        else:
            assert sum(counts.values()) == 4 and "fallback:no_intrinsics" not in counts
            assert summary["intrinsics"]["source"] == "prior" and "no window" in summary["intrinsics"]["reason"]
    with pytest.raises(SystemExit) as stop:  # argparse: one usage line naming the flag
        _infer(capsys, "--checkpoint", tiny_ckpt, "--input", folder, "--out", tmp_path / "x", "--pose", "magic")
    assert stop.value.code == 2 and "argument --pose: invalid choice: 'magic'" in capsys.readouterr().err


def test_the_trajectories_read_in_evo(tiny_ckpt, tmp_path, capsys):
    """evo (the reference trajectory tool) reads both trajectory files as savo wrote them."""
    file_interface = pytest.importorskip(
        "evo.tools.file_interface", reason="evo (a dev dependency: pip install -e '.[dev]') is not installed"
    )
    from savo.io.poses import read_trajectory

    folder = write_folder(tmp_path / "in", scene_frames(5))
    out = tmp_path / "out"
    rc, _, err = _infer(capsys, "--checkpoint", tiny_ckpt, "--input", folder, "--out", out, "--fx", "100",
                        "--no-colormap", "--no-plot")
    assert rc == 0, err
    ours = read_trajectory(out / "trajectory_tum.txt")
    kitti = file_interface.read_kitti_poses_file(str(out / "trajectory_kitti.txt"))
    tum = file_interface.read_tum_trajectory_file(str(out / "trajectory_tum.txt"))
    assert len(kitti.poses_se3) == len(tum.poses_se3) == 5
    np.testing.assert_allclose(np.stack(kitti.poses_se3), ours.poses, atol=1e-6)
    np.testing.assert_allclose(np.stack(tum.poses_se3), ours.poses, atol=1e-6)
    np.testing.assert_allclose(tum.timestamps, np.arange(5) / 10.0)


def test_infer_video_uses_its_fps(tiny_ckpt, tmp_path, capsys):
    import cv2

    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (150, 90))
    assert writer.isOpened()
    for f in scene_frames(4):
        writer.write(f[:, :, ::-1])
    writer.release()
    out = tmp_path / "out"
    rc, _, err = _infer(capsys, "--checkpoint", tiny_ckpt, "--input", video, "--out", out, "--no-colormap", "--no-plot")
    assert rc == 0, err
    from savo.io.poses import read_trajectory

    tum = read_trajectory(out / "trajectory_tum.txt")
    np.testing.assert_allclose(tum.timestamps, np.arange(4) / 25.0, atol=1e-6)
    assert not (out / "depth_color").exists() and not (out / "trajectory_top.png").exists()
    assert sorted(p.name for p in (out / "depth").iterdir()) == [f"{i:06d}.png" for i in range(4)]
    assert json.loads((out / "summary.json").read_text())["input_kind"] == "video"


def test_infer_errors_are_one_line(tiny_ckpt, tmp_path, capsys):
    folder = write_folder(tmp_path / "in", scene_frames(4))
    out = tmp_path / "out"

    def error(*args) -> str:
        rc, _, err = _infer(capsys, *args)
        assert rc == 2
        assert err.startswith("savo: error: ") and err.count("\n") == 1 and "Traceback" not in err
        return err

    assert "nope: input not found" in error("--checkpoint", tiny_ckpt, "--input", tmp_path / "nope", "--out", out)
    (tmp_path / "empty").mkdir()
    assert "holds no image" in error("--checkpoint", tiny_ckpt, "--input", tmp_path / "empty", "--out", out)
    bad_video = tmp_path / "broken.mp4"
    bad_video.write_bytes(b"\x00" * 1000)
    assert "broken.mp4: cannot open video" in error("--checkpoint", tiny_ckpt, "--input", bad_video, "--out", out)
    assert "no such checkpoint" in error("--checkpoint", tmp_path / "missing.pt", "--input", folder, "--out", out)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(tiny_ckpt.read_bytes()[:2000])  # truncated
    assert "corrupt.pt" in error("--checkpoint", corrupt, "--input", folder, "--out", out)
    assert "not both" in error("--checkpoint", tiny_ckpt, "--input", folder, "--out", out, "--calib", folder / "x", "--fx", "5")
    # An unreadable image in the middle of the stream is skipped with a warning
    # (tests/infer/test_infer_stream.py::test_unreadable_file_in_the_middle_is_skipped_and_counted).


def test_infer_real_kitti_frames_with_calib(tiny_ckpt, kitti_data, tmp_path, capsys):
    """Grey KITTI odometry frames (1226x370) with their real calib.txt (P0)."""
    from savo.geometry import resize_intrinsics
    from savo.io.kitti import intrinsics_from_calib

    seq = kitti_data / "kitti_odometry" / "sequences" / "06"
    out = tmp_path / "out"
    rc, _, err = _infer(
        capsys, "--checkpoint", tiny_ckpt, "--input", seq / "image_0", "--out", out, "--calib", seq / "calib.txt",
        "--max-frames", "3", "--no-colormap", "--no-plot",
    )
    assert rc == 0, err
    K0 = intrinsics_from_calib(seq / "calib.txt", "image_0")
    np.testing.assert_allclose(intrinsics_from_calib(out / "calib.txt"), K0, rtol=1e-9)  # the maps are native-size
    np.testing.assert_allclose(json.loads((out / "summary.json").read_text())["intrinsics_network"],
                               resize_intrinsics(K0, (370, 1226), (64, 96)), rtol=1e-9)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["native_size"] == [370, 1226] and summary["frames"] == 3
    assert summary["sources"] == ["000000.png", "000001.png", "000002.png"]

    rc, _, err = _infer(capsys, "--checkpoint", tiny_ckpt, "--input", seq / "image_0", "--out", out, "--calib", tmp_path / "none.txt")
    assert rc == 2 and "none.txt" in err and "not found" in err
