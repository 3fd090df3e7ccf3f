"""SfMLearner's snippet ATE / RE (Table 2) on hand-made and real trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from savo.errors import DataError
from savo.eval.pose_metrics import evaluate_pose
from savo.eval.snippet import snippet_errors
from savo.io.poses import Trajectory, read_trajectory, write_kitti_poses


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _straight(n: int, step: float = 1.0) -> np.ndarray:
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 2, 3] = step * np.arange(n)
    return poses


def _traj(poses, indices=None) -> Trajectory:
    return Trajectory(poses=poses, indices=np.arange(len(poses)) if indices is None else np.asarray(indices))


def _noisy(poses: np.ndarray, seed: int = 0, sigma: float = 0.05) -> np.ndarray:
    out = poses.copy()
    out[:, :3, 3] += np.random.default_rng(seed).normal(0, sigma, (len(poses), 3))
    return out


@pytest.mark.parametrize("seq, n", [("09", 1587), ("10", 1197)])
def test_snippet_count_on_the_real_sequences(kitti_data, seq, n):
    gt = read_trajectory(kitti_data / "kitti_odometry" / "poses" / f"{seq}.txt")
    assert len(gt) == n + 4
    r = evaluate_pose(gt, _traj(_noisy(gt.poses)), protocol="snippet")
    assert r["n"] == n
    assert set(r) == {"ate_mean", "ate_std", "re_mean", "re_std", "re_mean_deg", "re_std_deg", "n"}
    assert 0 < r["ate_mean"] < 0.1  # 5 cm noise
    assert evaluate_pose(gt, gt, protocol="snippet", snippet_length=3)["n"] == n + 2


def test_perfect_scaled_and_reframed_predictions_score_zero(kitti_data):
    gt = read_trajectory(kitti_data / "kitti_odometry" / "poses" / "10.txt").poses[:200]
    assert snippet_errors(gt, np.arange(200), gt, np.arange(200))["ate_mean"] == 0.0
    scaled = gt.copy()
    scaled[:, :3, 3] *= 2.0  # the scale is fitted per snippet
    r = snippet_errors(gt, np.arange(200), scaled, np.arange(200))
    assert r["ate_mean"] < 1e-12 and r["re_mean"] < 1e-7
    world = np.eye(4)
    world[:3, :3] = _rot_y(1.0)
    world[:3, 3] = (100.0, -3.0, 7.0)
    moved = world @ gt  # another world frame: snippets are re-expressed relative to their first frame
    r = snippet_errors(gt, np.arange(200), moved, np.arange(200))
    assert r["ate_mean"] < 1e-10 and r["re_mean"] < 1e-7


def test_lateral_drift_known_answer_is_root_sum_over_length_not_rmse():
    gt = _straight(50)
    pred = gt.copy()
    d = 0.1
    pred[:, 0, 3] = d * np.arange(50)  # drifts sideways by d per metre travelled
    r = snippet_errors(gt, np.arange(50), pred, np.arange(50), length=5)
    # g_k = (0,0,k), p_k = (kd,0,k): s = 1/(1+d^2), ||s p_k - g_k||^2 = k^2 d^2/(1+d^2), sum k^2 = 30
    expect = np.sqrt(30 * d**2 / (1 + d**2)) / 5
    assert r["ate_mean"] == pytest.approx(expect, rel=1e-12)
    assert r["ate_std"] == pytest.approx(0.0, abs=1e-15)
    assert r["n"] == 46
    assert r["re_mean"] == 0.0


def test_constant_yaw_drift_rotation_error():
    n, w = 30, 0.01
    gt = _straight(n)
    pred = gt.copy()
    for k in range(n):
        pred[k, :3, :3] = _rot_y(k * w)  # heading drifts by w per frame
    for L in (3, 5):
        r = snippet_errors(gt, np.arange(n), pred, np.arange(n), length=L)
        # relative rotation of frame k of the snippet is k*w; mean over k = 0..L-1
        assert r["re_mean"] == pytest.approx(w * (L - 1) / 2, rel=1e-9)
        assert r["re_std"] == pytest.approx(0.0, abs=1e-12)


def test_indexed_prediction_evaluates_only_runs_of_listed_frames(tmp_path):
    gt = _straight(40)
    frames = np.r_[0:10, 20:30]
    path = tmp_path / "pred.txt"
    write_kitti_poses(path, _noisy(gt[frames]), indices=frames)
    pred = read_trajectory(path)
    assert pred.format == "kitti_indexed"
    r = evaluate_pose(_traj(gt), pred, protocol="snippet", details=True)
    assert r["n"] == 6 + 6
    assert set(r["details"]["first_frame"]) == set(range(0, 6)) | set(range(20, 26))


def test_prediction_frames_outside_the_ground_truth(tmp_path):
    with pytest.raises(DataError, match="pred.txt.*no ground truth"):
        snippet_errors(_straight(10), np.arange(10), _straight(12), np.arange(12), pred_name="pred.txt")


def _turning_then_straight(n_turn: int, n_straight: int, yaw_deg: float) -> np.ndarray:
    """A drive that turns by ``yaw_deg`` a frame for ``n_turn`` frames, then goes straight."""
    poses = [np.eye(4)]
    for k in range(n_turn + n_straight):
        rel = np.eye(4)
        rel[:3, :3] = _rot_y(np.radians(yaw_deg) if k < n_turn else 0.0)
        rel[2, 3] = 1.0
        poses.append(poses[-1] @ rel)
    return np.stack(poses)


def test_split_by_turning_separates_turns_from_straights():
    from savo.eval.snippet import split_by_turning

    gt = _turning_then_straight(20, 30, yaw_deg=1.5)
    straight_prior = _straight(len(gt))  # constant velocity: exact on straights, blind to turns
    r = snippet_errors(gt, np.arange(len(gt)), straight_prior, np.arange(len(gt)), details=True)
    d = r["details"]
    split = split_by_turning(gt, d["first_frame"], d["ate"])
    # Snippets starting at 0..16 lie inside the turn (4 x 1.5 = 6 degrees); 17, 18, 19 turn 4.5, 3, 1.5.
    assert split["turning"]["n"] == 19 and split["straight"]["n"] == r["n"] - 19
    assert split["straight"]["ate_mean"] < 0.02 * split["turning"]["ate_mean"]
    n = split["turning"]["n"] + split["straight"]["n"]
    mean = (split["turning"]["n"] * split["turning"]["ate_mean"] + split["straight"]["n"] * split["straight"]["ate_mean"]) / n
    assert mean == pytest.approx(r["ate_mean"])
    never = split_by_turning(_straight(10), np.arange(6), np.ones(6))
    assert never["turning"] == {"n": 0, "ate_mean": None} and never["straight"]["n"] == 6


def test_split_by_turning_checks_its_inputs():
    from savo.eval.snippet import split_by_turning

    with pytest.raises(ValueError, match="same"):
        split_by_turning(_straight(10), np.arange(6), np.ones(5))
    with pytest.raises(ValueError, match="runs past"):
        split_by_turning(_straight(10), np.arange(7), np.ones(7))
