"""A lens with distortion: ``--calib`` files with distortion coefficients are read and every
frame is undistorted before the engine (savo.Odometry's ``distortion``), on the ray-cast hall
rendered through a barrel lens (exact K, exact poses)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from calibration_world import intrinsics, path, render
from savo.cli.main import main
from savo.infer.engine.odometry import Odometry

HW = (160, 400)
K = intrinsics(90.0, HW)
LENS = np.array([-0.35, 0.1, 0.0, 0.0, 0.0])  # a wide-angle dashcam's barrel: ~60 px at the corners
POSES = path(14, yaw_deg_per_frame=2.0)


@pytest.fixture(scope="module")
def distorted() -> list[np.ndarray]:
    return [render(T, K, HW, lens=LENS) for T in POSES]


def _rotation_error_deg(relative: np.ndarray) -> float:
    """Mean angle (deg) between the estimated and the true relative rotations."""
    errors = []
    for r, a, b in zip(relative, POSES[:-1], POSES[1:]):
        R = r[:3, :3].T @ (np.linalg.inv(a) @ b)[:3, :3]
        errors.append(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))
    return float(np.mean(errors))


def test_odometry_undistorts_what_the_lens_bends(distorted, tiny_ckpt):
    """The geometric pose of the barrel-lens drive: with the lens's coefficients its rotation
    error is that of a pinhole camera (measured 0.033 deg a step against 0.037 for the pinhole
    render); without them the bent rays cost it (0.084): the bound sits between."""
    errors = {}
    for name, lens in (("pinhole model", None), ("lens model", LENS)):
        vo = Odometry.from_checkpoint(tiny_ckpt, K=K, distortion=lens)
        for f in distorted:
            vo.step(np.repeat(f[..., None], 3, axis=2))
        assert vo.pose_sources[1:] == ["geometric"] * (len(distorted) - 1)
        errors[name] = _rotation_error_deg(vo.relative_poses)
    assert errors["lens model"] < 0.6 * errors["pinhole model"], errors
    assert errors["lens model"] < 0.06, errors


def test_savo_infer_reads_the_coefficients_of_an_opencv_yaml(distorted, tiny_ckpt, tmp_path, capsys):
    """savo infer --calib camera.yaml (OpenCV's FileStorage, with distortion): summary.json
    records the coefficients, the lens's size at the edges and that the frames were
    undistorted; calib.txt is the pinhole K of the undistorted frames; the trajectory is the
    engine's with the same coefficients."""
    from savo.io.kitti import intrinsics_from_calib

    folder = tmp_path / "frames"
    folder.mkdir()
    for i, f in enumerate(distorted):
        cv2.imwrite(str(folder / f"{i:06d}.png"), f)
    calib = tmp_path / "camera.yaml"
    fs = cv2.FileStorage(str(calib), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", LENS.reshape(1, -1))
    fs.release()
    out = tmp_path / "out"
    rc = main(["infer", "--quiet", "--checkpoint", str(tiny_ckpt), "--input", str(folder), "--calib", str(calib),
               "--out", str(out), "--no-colormap", "--no-plot"])
    assert rc == 0, capsys.readouterr().err
    rec = json.loads((out / "summary.json").read_text())["intrinsics"]
    assert rec["source"] == "given" and rec["undistorted"] is True
    np.testing.assert_allclose(rec["distortion_coefficients"], LENS)
    assert 40.0 < rec["distortion_edge_px"] < 120.0
    np.testing.assert_allclose(intrinsics_from_calib(out / "calib.txt"), K, rtol=1e-9)
    rows = np.loadtxt(out / "trajectory_kitti.txt").reshape(-1, 3, 4)
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3] = rows
    relative = np.linalg.inv(poses[:-1]) @ poses[1:]
    assert _rotation_error_deg(relative) < 0.06


def test_coefficients_that_fold_the_frame_are_a_clear_error(distorted, tiny_ckpt, tmp_path, capsys):
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, f in enumerate(distorted[:3]):
        cv2.imwrite(str(folder / f"{i:06d}.png"), f)
    calib = tmp_path / "calib.txt"
    calib.write_text("K: " + " ".join(map(str, K.reshape(-1))) + "\nD: -0.9 0 0 0\n")
    rc = main(["infer", "--quiet", "--checkpoint", str(tiny_ckpt), "--input", str(folder), "--calib", str(calib),
               "--out", str(tmp_path / "out"), "--no-colormap", "--no-plot"])
    err = capsys.readouterr().err
    assert rc == 2 and "calib.txt" in err and "fold" in err and "Traceback" not in err
