"""Full-trajectory ATE agrees with evo (the field's reference tool) on a real KITTI trajectory."""

from __future__ import annotations

import numpy as np
import pytest

from savo.eval.kitti_odometry_metrics import kitti_odometry_errors
from savo.eval.pose_metrics import absolute_trajectory_error
from savo.io.poses import read_trajectory

evo_trajectory = pytest.importorskip("evo.core.trajectory", reason="evo (a dev dependency) is not installed")
evo_metrics = pytest.importorskip("evo.core.metrics", reason="evo (a dev dependency) is not installed")


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _prediction(gt: np.ndarray) -> np.ndarray:
    """gt moved by a similarity (rotated, scaled by 0.37, shifted), with drift and noise."""
    rng = np.random.default_rng(0)
    R = _rot(np.array([0.2, 1.0, -0.1]), 0.6)
    pred = gt.copy()
    noisy = gt[:, :3, 3] + rng.normal(0, 0.5, (len(gt), 3)) + np.linspace(0, 3, len(gt))[:, None]
    pred[:, :3, 3] = 0.37 * noisy @ R.T + np.array([5.0, -2.0, 10.0])
    pred[:, :3, :3] = R @ gt[:, :3, :3]
    return pred


def _evo_ate(gt: np.ndarray, pred: np.ndarray, correct_scale: bool) -> float:
    ref = evo_trajectory.PosePath3D(poses_se3=list(gt))
    est = evo_trajectory.PosePath3D(poses_se3=list(pred))
    est.align(ref, correct_scale=correct_scale)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return float(ape.get_statistic(evo_metrics.StatisticsType.rmse))


@pytest.mark.parametrize("seq", ["09", "10"])
def test_ate_matches_evo_ape_with_se3_and_sim3_alignment(kitti_data, seq):
    gt = read_trajectory(kitti_data / "kitti_odometry" / "poses" / f"{seq}.txt").poses
    pred = _prediction(gt)
    for align, correct_scale in (("6dof", False), ("7dof", True)):
        ours = absolute_trajectory_error(gt[:, :3, 3], pred[:, :3, 3], align)
        ref = _evo_ate(gt, pred, correct_scale)
        assert abs(ours - ref) <= 1e-6 * ref, (align, ours, ref)
        # the kitti protocol re-expresses both trajectories first: a rigid change of each
        # that Umeyama absorbs, so its ATE is evo's too
        idx = np.arange(len(gt))
        kitti = kitti_odometry_errors(gt, idx, pred, idx, align=align)["ate"]
        assert abs(kitti - ref) <= 1e-6 * ref, (align, kitti, ref)
    # Sim(3) fits the 0.37 scale, SE(3) cannot: their ATEs differ by orders of magnitude
    assert _evo_ate(gt, pred, False) > 10 * _evo_ate(gt, pred, True)


def test_umeyama_matches_evo(kitti_data):
    from evo.core.geometry import umeyama_alignment as evo_umeyama

    from savo.geometry.alignment import umeyama_alignment

    gt = read_trajectory(kitti_data / "kitti_odometry" / "poses" / "09.txt").poses
    pred = _prediction(gt)
    for with_scale in (False, True):
        R, t, s = umeyama_alignment(pred[:, :3, 3], gt[:, :3, 3], with_scale)
        R_evo, t_evo, s_evo = evo_umeyama(pred[:, :3, 3].T, gt[:, :3, 3].T, with_scale)
        np.testing.assert_allclose(R, R_evo, atol=1e-9)
        np.testing.assert_allclose(t, t_evo, atol=1e-6)
        assert s == pytest.approx(s_evo, rel=1e-9)
