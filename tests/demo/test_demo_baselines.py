"""Baselines of savo demo with known answers, and the verdict logic."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from savo.demo.baselines import (
    constant_depth_predictions,
    constant_velocity_trajectory,
    mean_relative_motion,
    train_mean_depth,
    zero_motion_trajectory,
)
from savo.demo.pipeline import depth_metrics, pose_metrics, split_sequences
from savo.demo.report import compute_verdict
from savo.geometry import euler_to_matrix


def _step(yaw: float, forward: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = euler_to_matrix(torch.tensor([0.0, yaw, 0.0], dtype=torch.float64)).numpy()
    T[2, 3] = forward
    return T


def _straight(n: int, speed: float) -> np.ndarray:
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 2, 3] = speed * np.arange(n)
    return poses


def test_zero_motion_stays_at_the_origin():
    traj = zero_motion_trajectory(7)
    assert traj.shape == (7, 4, 4)
    np.testing.assert_array_equal(traj, np.tile(np.eye(4), (7, 1, 1)))
    with pytest.raises(ValueError):
        zero_motion_trajectory(0)


def test_zero_motion_errors_are_those_of_scale_zero():
    # Straight at 1 m/frame: each 5-frame snippet has positions 0..4 m along z, so with
    # scale 0 the snippet ATE is sqrt(0 + 1 + 4 + 9 + 16) / 5; the full-trajectory ATE is
    # the RMS distance from the start.
    gt = _straight(12, 1.0)
    metrics, gt_pos, pred_pos = pose_metrics(gt, zero_motion_trajectory(12))
    assert metrics["snippet"]["n"] == 8
    assert metrics["snippet"]["ate_mean"] == pytest.approx(math.sqrt(30.0) / 5.0)
    assert metrics["snippet"]["ate_std"] == pytest.approx(0.0, abs=1e-12)
    assert metrics["kitti"]["ate"] == pytest.approx(math.sqrt(np.mean(np.arange(12.0) ** 2)))
    assert metrics["kitti"]["rpe_trans"] == pytest.approx(1.0)
    assert metrics["kitti"]["align"].startswith("none")
    np.testing.assert_allclose(pred_pos, 0.0)
    np.testing.assert_allclose(gt_pos[:, 2], np.arange(12.0))


def test_mean_relative_motion_averages_training_steps():
    # Two training drives: 10 steps of (yaw 0.02, 1 m) and 30 steps of (yaw -0.02, 2 m).
    # The mean is over the 40 steps: yaw (10*0.02 - 30*0.02)/40 = -0.01, forward 1.75 m.
    a = constant_velocity_trajectory(_step(0.02, 1.0), 11)
    b = constant_velocity_trajectory(_step(-0.02, 2.0), 31)
    mean = mean_relative_motion([a, b])
    np.testing.assert_allclose(mean, _step(-0.01, 1.75), atol=1e-9)
    # A trajectory with one frame has no step and changes nothing.
    np.testing.assert_allclose(mean_relative_motion([a, np.eye(4)[None]]), _step(0.02, 1.0), atol=1e-12)


def test_constant_velocity_repeats_the_step_and_is_exact_on_a_constant_velocity_drive():
    step = _step(0.01, 0.8)
    traj = constant_velocity_trajectory(step, 20)
    np.testing.assert_allclose(traj[0], np.eye(4))
    np.testing.assert_allclose(np.linalg.inv(traj[:-1]) @ traj[1:], np.tile(step, (19, 1, 1)), atol=1e-12)
    metrics, _, _ = pose_metrics(traj, constant_velocity_trajectory(step, 20))
    assert metrics["snippet"]["ate_mean"] == pytest.approx(0.0, abs=1e-9)
    assert metrics["kitti"]["ate"] == pytest.approx(0.0, abs=1e-9)
    # The snippet scale absorbs a wrong speed, not a wrong heading.
    slower, _, _ = pose_metrics(traj, constant_velocity_trajectory(_step(0.01, 0.4), 20))
    turning, _, _ = pose_metrics(traj, constant_velocity_trajectory(_step(-0.05, 0.8), 20))
    assert slower["snippet"]["ate_mean"] == pytest.approx(0.0, abs=1e-9)
    assert turning["snippet"]["ate_mean"] > 1e-3


def test_train_mean_depth_ignores_sky_and_is_the_constant_depth_baseline():
    maps = [np.array([[0.0, 2.0], [4.0, 0.0]]), np.array([[6.0]])]
    assert train_mean_depth(maps) == pytest.approx(4.0)
    with pytest.raises(ValueError):
        train_mean_depth([np.zeros((2, 2))])
    rng = np.random.default_rng(0)
    gts = [np.where(rng.random((8, 12)) < 0.2, 0.0, rng.uniform(2.0, 90.0, (8, 12))) for _ in range(3)]
    shapes = [g.shape for g in gts]
    near = depth_metrics(gts, constant_depth_predictions(1.0, shapes), pred_is_depth=True)
    far = depth_metrics(gts, constant_depth_predictions(100.0, shapes), pred_is_depth=True)
    for cap in ("80", "50"):
        assert near[cap]["n"] == 3
        for k in ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"):
            assert near[cap][k] == pytest.approx(far[cap][k])
    # Exact ground truth as prediction scores perfectly.
    # The predictions go through float32, so abs_rel is 0 to float32 rounding (1e-6 is about
    # ten ulps of the ratios); every pixel is within 1.25 of its truth, so a1 is exactly 1.
    perfect = depth_metrics(gts, [np.where(g > 0, g, 1.0) for g in gts], pred_is_depth=True)
    for cap in ("80", "50"):
        assert perfect[cap]["abs_rel"] == pytest.approx(0.0, abs=1e-6)
        assert perfect[cap]["rmse"] == pytest.approx(0.0, abs=1e-4)
        assert perfect[cap]["a1"] == 1.0


def test_split_keeps_the_last_two_sequences_for_testing():
    assert split_sequences(["03", "00", "02", "01", "04"]) == (["00", "01"], "02", ["03", "04"])
    with pytest.raises(Exception):
        split_sequences(["00", "01", "02"])


def test_extra_training_sequences_leave_the_held_out_ones_unchanged():
    # Seven sequences and three more for training: validation and test stay 04 and 05-06,
    # as in the world without the extra ones (sequence i does not depend on the count).
    names = [f"{i:02d}" for i in range(10)]
    assert split_sequences(names, extra_train=3) == (["00", "01", "02", "03", "07", "08", "09"], "04", ["05", "06"])
    assert split_sequences(names[:7]) == (["00", "01", "02", "03"], "04", ["05", "06"])
    with pytest.raises(Exception, match="besides its 7 extra"):
        split_sequences(names, extra_train=7)


def test_the_demo_world_counts_its_extra_sequences():
    from savo.demo.pipeline import DemoOptions, DemoWorld, _demo_config, _world
    from savo.errors import ConfigError

    opts = DemoOptions(out="unused", minutes=10, extra_train=4)
    world = _world(opts)
    assert (world.sequences, world.extra_train) == (7, 4)
    assert _demo_config(opts, "cpu", world).data.synth.sequences == 11
    assert _world(DemoOptions(out="unused", minutes=10)).extra_train == 0
    with pytest.raises(ConfigError, match="extra training"):
        DemoWorld(extra_train=-1)


def _results(trained_abs_rel: float, trained_ate: float, trained_re: float = 0.005, yaw_gain: float = 0.9) -> dict:
    depth = lambda v: {"80": {"abs_rel": v}, "50": {"abs_rel": v}}  # noqa: E731

    def pose(ate, re, motion=None):
        entry = {"snippet": {"ate_mean": ate, "re_mean": re}}
        if motion is not None:
            entry["motion"] = motion
        return {"08": entry}

    return {
        "trained": {
            "depth": depth(trained_abs_rel),
            "pose": pose(trained_ate, trained_re, {"yaw_gain": yaw_gain, "yaw_corr": 0.95}),
        },
        "untrained": {"depth": depth(0.40), "pose": pose(0.50, 0.03)},
        "train_mean_depth": {"depth": depth(0.45)},
        "zero_motion": {"pose": pose(0.60, 0.02)},
        "constant_velocity": {"pose": pose(0.05, 0.021)},
    }


def test_verdict_follows_the_numbers():
    good = compute_verdict(_results(0.20, 0.30), ["08"], train_steps=500, minutes=10)
    assert good["learned"] is True
    assert "The model learned depth and odometry" in good["summary"]
    below = [c for c in good["checks"] if c["metric"] in ("abs_rel", "ate_mean")]
    assert all(c["passed"] == (c["trained"] < 0.99 * c["other"]) for c in below)
    # 2 caps x 2 depth baselines + zero-motion ATE + rotation (RE <= half zero motion's) + turns
    assert sum(c["required"] for c in good["checks"]) == 7
    cv = [c for c in good["checks"] if c["baseline"] == "constant_velocity"]
    assert len(cv) == 1 and not cv[0]["passed"] and not cv[0]["required"] and "does NOT beat" in cv[0]["text"]

    bad = compute_verdict(_results(0.42, 0.30), ["08"], train_steps=3, minutes=1)
    assert bad["learned"] is False
    failed = [c for c in bad["checks"] if c["required"] and not c["passed"]]
    assert [c["baseline"] for c in failed] == ["untrained", "untrained"]  # beats train mean, not untrained
    assert "No clear learning" in bad["summary"] and "quick look" in bad["summary"]
    assert all(c["text"] in bad["summary"] for c in failed)


def test_a_failed_verdict_on_a_slow_machine_suggests_a_budget():
    # The slow hour's run: 461 steps in 484 s of a 10-minute budget, rotation just failed.
    slow = compute_verdict(_results(0.20, 0.30, trained_re=0.0105), ["08"], train_steps=461, minutes=10, train_s=484.0)
    assert slow["learned"] is False
    assert "0.95 steps a second" in slow["summary"] and "only 461 steps" in slow["summary"]
    assert "rerun with --minutes 20." in slow["summary"]  # (1000 / 0.95 + 116 s) rounded up to 5 minutes
    # Enough steps, or a pass: no hint; a quick look keeps its own note.
    assert "rerun with" not in compute_verdict(_results(0.20, 0.30, trained_re=0.0105), ["08"], 900, 10, 484.0)["summary"]
    assert "rerun with" not in compute_verdict(_results(0.20, 0.30), ["08"], 461, 10, 484.0)["summary"]
    assert "rerun with" not in compute_verdict(_results(0.42, 0.30), ["08"], 30, 1, 20.0)["summary"]


def test_verdict_requires_rotation_and_turns():
    # Good depth and ATE, but the rotations are those of zero motion: not learned.
    flat = compute_verdict(_results(0.20, 0.30, trained_re=0.019, yaw_gain=0.04), ["08"], train_steps=500, minutes=10)
    assert flat["learned"] is False
    failed = {c["metric"]: c for c in flat["checks"] if c["required"] and not c["passed"]}
    assert set(failed) == {"re_mean", "yaw_gain"}
    assert "is NOT at most 0.5x" in failed["re_mean"]["text"] and "0.04" in failed["yaw_gain"]["text"]
    # Exactly half of zero motion's RE passes; the yaw gain must lie in 0.5-1.5.
    half = compute_verdict(_results(0.20, 0.30, trained_re=0.01, yaw_gain=1.6), ["08"], train_steps=500, minutes=10)
    status = {c["metric"]: c["passed"] for c in half["checks"] if c["required"] and c["kind"] == "pose"}
    assert status == {"ate_mean": True, "re_mean": True, "yaw_gain": False}

    # Less than 1 % better is a tie, not a win.
    tie = compute_verdict(_results(0.398, 0.30), ["08"], train_steps=3, minutes=10)
    vs_untrained = [c for c in tie["checks"] if c["kind"] == "depth" and c["baseline"] == "untrained"]
    assert all(not c["passed"] and "(-0.5 %)" in c["text"] for c in vs_untrained)
    assert tie["learned"] is False
