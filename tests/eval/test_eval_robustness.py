"""Evaluation inputs that are not what they claim (issue 13): pose files whose rotations are
not rotations, ground truth shorter than the prediction or without common frames, depth
predictions of the wrong shape or dtype, an output path that is a folder."""

from __future__ import annotations

import json

import numpy as np
import pytest

from robustness_helpers import user_error
from savo.cli.main import main
from savo.errors import DataError
from savo.io.poses import read_trajectory, write_kitti_poses


def _straight(n: int) -> np.ndarray:
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 2, 3] = np.arange(n) * 0.5
    return poses


def _run(capsys, *args) -> tuple[int, str]:
    rc = main([str(a) for a in args])
    return rc, capsys.readouterr().err


@pytest.fixture
def gt(tmp_path):
    path = tmp_path / "gt.txt"
    write_kitti_poses(path, _straight(30))
    return path


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda P: P[:, :3, :3].__imul__(2.0), "R^T R is off the identity by 3"),
        (lambda P: P[:, 0, :3].__imul__(-1.0), "a reflection (det -1)"),
        (lambda P: P[:, :3, :3].__imul__(0.0), "R^T R is off the identity by 1"),
    ],
)
def test_pose_file_whose_rotations_are_not_rotations(change, message, gt, tmp_path, capsys):
    poses = _straight(30)
    change(poses[5:])
    bad = tmp_path / "bad.txt"
    write_kitti_poses(bad, poses)
    for args in (["--gt", gt, "--pred", bad], ["--gt", bad, "--pred", gt, "--protocol", "snippet"]):
        rc, err = _run(capsys, "eval-pose", *args)
        line = user_error(err, bad, "line 6:")
        assert rc == 2 and "not a rotation matrix" in line and message in line and "25 such line(s)" in line


def test_rounded_rotations_are_still_rotations(tmp_path):
    """Printed poses (KITTI's 6 significant digits) are within the tolerance."""
    angle = np.linspace(0, 3, 20)
    poses = np.tile(np.eye(4), (20, 1, 1))
    poses[:, 0, 0] = poses[:, 2, 2] = np.cos(angle)
    poses[:, 0, 2], poses[:, 2, 0] = np.sin(angle), -np.sin(angle)
    path = tmp_path / "rounded.txt"
    path.write_text("".join(" ".join(f"{v:.6e}" for v in p[:3].reshape(-1)) + "\n" for p in poses))
    assert len(read_trajectory(path)) == 20


def test_tum_file_with_a_zero_quaternion(tmp_path):
    path = tmp_path / "traj.tum"
    path.write_text("0.0 0 0 0 0 0 0 1\n0.1 0 0 1 0 0 0 0\n")
    with pytest.raises(DataError, match="traj.tum: line 2: the quaternion qx qy qz qw is zero"):
        read_trajectory(path)


def test_ground_truth_shorter_than_the_prediction_or_without_common_frames(gt, tmp_path, capsys):
    short = tmp_path / "short.txt"
    write_kitti_poses(short, _straight(10))
    rc, err = _run(capsys, "eval-pose", "--gt", short, "--pred", gt)
    line = user_error(err, gt)
    assert rc == 2 and "20 predicted frame(s) have no ground truth" in line and "covers frames 0-9" in line
    elsewhere = tmp_path / "indexed.txt"
    write_kitti_poses(elsewhere, _straight(5), indices=np.arange(100, 105))
    for protocol in ("kitti", "snippet"):
        rc, err = _run(capsys, "eval-pose", "--gt", gt, "--pred", elsewhere, "--protocol", protocol)
        assert rc == 2 and "5 predicted frame(s) have no ground truth (first: [100" in user_error(err, elsewhere)


@pytest.fixture
def depth_gt(tmp_path):
    rng = np.random.default_rng(0)
    path = tmp_path / "gt.npz"
    np.savez(path, data=(rng.random((3, 24, 32)) * 30 + 1).astype(np.float32))
    return path


@pytest.mark.parametrize(
    "pred, message",
    [
        (np.ones((3, 12, 16, 3), np.float32), "predictions must be (N, h, w) or (N, 1, h, w), got (3, 12, 16, 3)"),
        (np.ones((3, 1, 16), np.float32), "maps of at least 2x2 pixels"),
        (np.ones((2, 12, 16), np.float32), "2 predictions for 3 ground-truth maps"),
        (np.ones((3, 12, 16), np.complex64), "real numbers (float32 / float64), got dtype complex64"),
        (np.ones((3, 12, 16), bool), "got dtype bool"),
        (np.full((3, 12, 16), np.nan, np.float32), "prediction 0 contains NaN or infinite values"),
    ],
)
def test_depth_predictions_of_the_wrong_shape_or_dtype(pred, message, depth_gt, tmp_path, capsys):
    path = tmp_path / "pred.npy"
    np.save(path, pred)
    rc, err = _run(capsys, "eval-depth", "--pred-npy", path, "--gt-npz", depth_gt, "--no-garg-crop")
    assert rc == 2 and message in user_error(err, path)


def test_depth_predictions_that_are_not_an_array(depth_gt, tmp_path, capsys):
    path = tmp_path / "pred.npy"
    path.write_text("0.5 0.5 0.5\n")
    rc, err = _run(capsys, "eval-depth", "--pred-npy", path, "--gt-npz", depth_gt)
    assert rc == 2 and "not a .npy array" in user_error(err, path)


def test_json_output_that_is_a_folder_or_under_a_file(gt, depth_gt, tmp_path, capsys):
    (tmp_path / "results").mkdir()
    rc, err = _run(capsys, "eval-pose", "--gt", gt, "--pred", gt, "--json", tmp_path / "results")
    assert rc == 2 and "is a folder; expected the name of a file to write" in user_error(err, tmp_path / "results")
    pred = tmp_path / "pred.npy"
    np.save(pred, np.ones((3, 12, 16), np.float32))
    rc, err = _run(capsys, "eval-depth", "--pred-npy", pred, "--gt-npz", depth_gt, "--json", tmp_path / "results")
    assert rc == 2 and "--json" in user_error(err, tmp_path / "results")
    rc, err = _run(capsys, "eval-depth", "--pred-npy", pred, "--gt-npz", depth_gt, "--json", gt / "depth.json")
    assert rc == 2 and "is a file, not a folder" in user_error(err, gt)


def test_report_out_that_is_a_folder(tmp_path, capsys):
    result = tmp_path / "depth.json"
    depth = {"abs_rel": 0.1, "sq_rel": 1.0, "rmse": 5.0, "rmse_log": 0.2, "a1": 0.9, "a2": 0.95, "a3": 0.98, "n": 3, "cap": 80.0}
    result.write_text(json.dumps({"name": "Ours", "depth": depth}))
    (tmp_path / "tables").mkdir()
    rc, err = _run(capsys, "report", result, "--out", tmp_path / "tables")
    assert rc == 2 and "is a folder; expected the name of a file to write" in user_error(err, tmp_path / "tables")
