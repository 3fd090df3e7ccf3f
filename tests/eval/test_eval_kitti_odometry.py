"""KITTI odometry devkit metrics (kitti-odom-eval) on hand-made and real trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from savo.eval.kitti_odometry_metrics import kitti_odometry_errors, segment_errors, trajectory_distances
from savo.eval.pose_metrics import devkit_rotation_angle, evaluate_pose, rotation_angle_np
from savo.io.poses import Trajectory, read_trajectory

LENGTHS = (100, 200, 300, 400, 500, 600, 700, 800)


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _straight(n: int) -> np.ndarray:
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 2, 3] = np.arange(n, dtype=np.float64)  # 1 m per frame along z
    return poses


def _errors(gt, pred, align="none", pred_frames=None):
    idx = np.arange(len(gt)) if pred_frames is None else np.asarray(pred_frames)
    return kitti_odometry_errors(gt, np.arange(len(gt)), pred, idx, align=align, details=True)


def _segments_naive(gt: np.ndarray, usable=lambda first, last: True):
    """(first, last, length) of every devkit segment, by a plain scan of the path length."""
    pos = gt[:, :3, 3]
    dist = [0.0]
    for i in range(1, len(gt)):
        dist.append(dist[-1] + float(np.linalg.norm(pos[i] - pos[i - 1])))
    out = []
    for first in range(0, len(gt), 10):
        for length in LENGTHS:
            last = next((i for i in range(first, len(gt)) if dist[i] > dist[first] + length), None)
            if last is not None and usable(first, last):
                out.append((first, last, length))
    return out


def test_perfect_prediction_scores_zero(kitti_data):
    gt = read_trajectory(kitti_data / "kitti_odometry" / "poses" / "07.txt")
    r = evaluate_pose(gt, gt, protocol="kitti", align="none")
    assert set(r) == {"t_err", "r_err", "ate", "rpe_trans", "rpe_rot"}
    assert r["t_err"] < 1e-9 and r["ate"] < 1e-9 and r["rpe_trans"] < 1e-9
    assert r["r_err"] < 1e-5 and r["rpe_rot"] < 1e-5  # acos's floor near 1 (~1e-8 rad)


def test_scaled_straight_line_is_1_percent_without_alignment_and_0_with_scale():
    gt = _straight(1001)
    pred = gt.copy()
    pred[:, :3, 3] *= 1.01
    r = _errors(gt, pred, "none")
    # a segment of length L ends at the first frame beyond L metres: L + 1 m travelled (1 m steps)
    segs = _segments_naive(gt)
    assert r["t_err"] == pytest.approx(100 * np.mean([0.01 * (L + 1) / L for _, _, L in segs]), rel=1e-9)
    assert 1.0 < r["t_err"] < 1.011
    assert r["r_err"] == pytest.approx(0.0, abs=1e-12)
    assert r["ate"] == pytest.approx(0.01 * np.sqrt(np.mean(np.arange(1001.0) ** 2)), rel=1e-9)
    assert r["rpe_trans"] == pytest.approx(0.01, rel=1e-9)
    for align in ("scale", "scale_7dof", "7dof"):
        s = _errors(gt, pred, align)
        assert s["t_err"] < 1e-9 and s["ate"] < 1e-9, align


def test_real_seq00_scaled_positions_give_the_chord_weighted_error(kitti_data):
    gt = read_trajectory(kitti_data / "kitti_odometry" / "poses" / "00.txt").poses
    pred = gt.copy()
    pred[:, :3, 3] *= 1.01
    r = _errors(gt, pred, "none")
    # Each segment's error is 1 % of its chord; on the curvy seq 00 the chord is shorter than the path.
    segs = _segments_naive(gt)
    chord = [np.linalg.norm(gt[b, :3, 3] - gt[a, :3, 3]) / L for a, b, L in segs]
    assert len(r["details"]["segments"]) == len(segs)
    assert r["t_err"] == pytest.approx(100 * 0.01 * np.mean(chord), rel=1e-6)  # GT rotations: ~1e-7 orthonormal
    assert 0.5 < r["t_err"] <= 1.0
    assert _errors(gt, pred, "scale")["t_err"] < 1e-9


def test_lateral_drift_known_answer():
    n = 1001
    gt = _straight(n)
    pred = gt.copy()
    pred[:, 0, 3] = 0.01 * np.arange(n)  # 1 cm sideways per metre
    r = _errors(gt, pred, "none")
    # on a 1 m/frame line the devkit's last frame is first + length + 1: the offset is 0.01 (L + 1)
    segs = _segments_naive(gt)
    assert all(b - a == L + 1 for a, b, L in segs)
    expect = 100 * np.mean([0.01 * (L + 1) / L for _, _, L in segs])
    assert r["t_err"] == pytest.approx(expect, rel=1e-9)
    assert r["rpe_trans"] == pytest.approx(0.01, rel=1e-9)


def test_constant_yaw_drift_known_answer():
    n, w = 1001, 1e-4  # 1e-4 rad of heading drift per frame (per metre)
    gt = _straight(n)
    pred = np.tile(np.eye(4), (n, 1, 1))
    step = np.eye(4)
    step[:3, :3] = _rot_y(w)
    step[2, 3] = 1.0
    for k in range(1, n):
        pred[k] = pred[k - 1] @ step  # the same motion each frame, slowly turning
    r = _errors(gt, pred, "none")
    segs = _segments_naive(gt)
    expect = np.mean([(L + 1) * w / L for _, _, L in segs]) / np.pi * 180 * 100
    assert r["r_err"] == pytest.approx(expect, rel=1e-6)
    assert r["rpe_rot"] == pytest.approx(np.degrees(w), rel=1e-6)
    assert r["rpe_trans"] < 1e-9  # each relative motion has the right translation


def test_similarity_transformed_prediction_alignment_modes(kitti_data):
    gt = read_trajectory(kitti_data / "kitti_odometry" / "poses" / "04.txt").poses
    R, t, s = _rot_y(0.7), np.array([3.0, -1.0, 20.0]), 0.25
    pred = gt.copy()
    pred[:, :3, :3] = R @ gt[:, :3, :3]
    pred[:, :3, 3] = s * (gt[:, :3, 3] @ R.T + t)
    # Re-expression relative to the first frame removes the rigid part; the scale remains.
    for align in ("scale", "scale_7dof", "7dof"):
        r = _errors(gt, pred, align)
        assert r["t_err"] < 1e-6 and r["ate"] < 1e-6, align
    for align in ("none", "6dof"):
        r = _errors(gt, pred, align)
        assert r["t_err"] > 50 and r["ate"] > 10, align
    # A similarity applied after re-expression (a rotated world): only 7dof recovers it.
    rel = np.linalg.inv(gt[0]) @ gt
    bent = rel.copy()
    bent[:, :3, :3] = _rot_y(0.3) @ rel[:, :3, :3]
    bent[:, :3, 3] = 2.0 * rel[:, :3, 3] @ _rot_y(0.3).T
    bent = np.linalg.inv(bent[0]) @ bent  # keep the first pose at the identity
    assert _errors(gt, bent, "7dof")["ate"] < 1e-6
    assert _errors(gt, bent, "6dof")["ate"] > 1.0


def test_indexed_prediction_counts_only_segments_with_both_ends_predicted():
    n = 1001
    gt = _straight(n)
    pred = gt.copy()
    pred[:, 0, 3] = 0.01 * np.arange(n)
    frames = np.arange(0, 500)
    r = _errors(gt, pred[frames], "none", pred_frames=frames)
    segs = _segments_naive(gt, lambda a, b: a < 500 and b < 500)
    assert len(r["details"]["segments"]) == len(segs) > 0
    assert r["t_err"] == pytest.approx(100 * np.mean([0.01 * (L + 1) / L for _, _, L in segs]), rel=1e-9)
    # the gt path length is measured over all frames; a subsampled prediction keeps the
    # segments whose two ends it predicts (here: both ends multiples of 3)
    every_third = np.arange(0, n, 3)
    r = _errors(gt, pred[every_third], "none", pred_frames=every_third)
    segs = _segments_naive(gt, lambda a, b: a % 3 == 0 and b % 3 == 0)
    assert len(r["details"]["segments"]) == len(segs) > 0
    assert r["t_err"] == pytest.approx(100 * np.mean([0.01 * (L + 1) / L for _, _, L in segs]), rel=1e-9)


def test_short_trajectory_has_no_segments():
    r = evaluate_pose(Trajectory(_straight(50), np.arange(50)), Trajectory(_straight(50), np.arange(50)), "kitti")
    assert r["t_err"] is None and r["r_err"] is None and r["ate"] == 0.0


def test_distances_and_rotation_angles():
    gt = _straight(5)
    np.testing.assert_allclose(trajectory_distances(gt), [0, 1, 2, 3, 4])
    assert segment_errors(gt, gt, np.ones(5, bool)).shape == (0, 5)
    rng = np.random.default_rng(0)
    for _ in range(20):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0.01, 3.1)
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
        assert devkit_rotation_angle(R) == pytest.approx(angle, rel=1e-9)
        assert rotation_angle_np(R) == pytest.approx(angle, rel=1e-9)
