"""Motion decomposition: yaw gain / correlation, direction error, step-size spread."""

from __future__ import annotations

import math

import numpy as np
import pytest

from savo.eval.motion_diagnostics import motion_diagnostics, relative_motions


def _yaw(a: float) -> np.ndarray:
    # Rotation about the camera's y axis (down): positive turns the camera to the right.
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _trajectory(yaws, steps, tilt_deg: float = 0.0, lean_deg: float = 0.0) -> np.ndarray:
    """Camera-to-world poses of a camera that turns by yaws[i] and moves steps[i] forward,
    the step tilted down by ``tilt_deg`` and leaning right by ``lean_deg`` (y points down)."""
    tilt, lean = math.radians(tilt_deg), math.radians(lean_deg)
    t_dir = np.array([math.cos(tilt) * math.sin(lean), math.sin(tilt), math.cos(tilt) * math.cos(lean)])
    poses = [np.eye(4)]
    for a, d in zip(yaws, steps):
        rel = np.eye(4)
        rel[:3, :3] = _yaw(a)
        rel[:3, 3] = d * t_dir
        poses.append(poses[-1] @ rel)
    return np.stack(poses)


@pytest.fixture
def drive():
    rng = np.random.default_rng(0)
    yaws = 0.01 * np.sin(np.linspace(0, 6, 60)) + 0.001 * rng.standard_normal(60)
    steps = 1.0 + 0.3 * rng.random(60)
    return yaws, steps


def test_perfect_prediction(drive):
    yaws, steps = drive
    gt = _trajectory(yaws, steps)
    d = motion_diagnostics(gt, gt)
    assert d["yaw_gain"] == pytest.approx(1.0)
    assert d["yaw_corr"] == pytest.approx(1.0)
    assert d["rotation_error_deg"] == pytest.approx(0.0, abs=1e-6)
    assert d["direction_error_deg"] == pytest.approx(0.0, abs=1e-4)
    assert d["step_spread"] == pytest.approx(0.0, abs=1e-9)
    assert d["frames"] == 60 and d["moving_frames"] == 60


def test_turns_too_small_give_the_gain(drive):
    yaws, steps = drive
    d = motion_diagnostics(_trajectory(yaws, steps), _trajectory(0.04 * yaws, steps))
    assert d["yaw_gain"] == pytest.approx(0.04, rel=1e-3)
    assert d["yaw_corr"] == pytest.approx(1.0, abs=1e-6)  # right direction, 25x too small
    assert d["rotation_error_deg"] > 0.1


def test_wrong_way_and_no_turns(drive):
    yaws, steps = drive
    gt = _trajectory(yaws, steps)
    assert motion_diagnostics(gt, _trajectory(-yaws, steps))["yaw_gain"] == pytest.approx(-1.0, rel=1e-3)
    still = motion_diagnostics(gt, _trajectory(0 * yaws, steps))
    assert still["yaw_gain"] == pytest.approx(0.0, abs=1e-12)


def test_direction_and_step_spread_are_scale_free(drive):
    yaws, steps = drive
    gt = _trajectory(yaws, steps)
    tilted = motion_diagnostics(gt, _trajectory(yaws, 0.2 * steps, tilt_deg=4.0))
    assert tilted["direction_error_deg"] == pytest.approx(4.0, abs=1e-3)
    assert tilted["step_spread"] == pytest.approx(0.0, abs=1e-9)  # one global scale: no spread
    assert tilted["step_scale"] == pytest.approx(0.2)
    constant = motion_diagnostics(gt, _trajectory(yaws, np.full_like(steps, steps.mean())))
    ratio = steps.mean() / steps
    assert constant["step_spread"] == pytest.approx(ratio.std() / ratio.mean(), rel=1e-9)


def test_lean_is_signed_and_separates_a_bias_from_scatter(drive):
    yaws, steps = drive
    gt = _trajectory(yaws, steps)
    left_down = motion_diagnostics(gt, _trajectory(yaws, steps, tilt_deg=0.3, lean_deg=-0.6))
    assert left_down["lateral_lean_deg"] == pytest.approx(-0.6, abs=1e-3)
    assert left_down["vertical_lean_deg"] == pytest.approx(-0.3, abs=1e-3)
    assert left_down["direction_error_deg"] == pytest.approx(math.hypot(0.6, 0.3), abs=1e-2)
    # Leaning 1 degree either way in turn: as large a direction error, no lean.
    poses = [np.eye(4)]
    for k, (a, d) in enumerate(zip(yaws, steps)):
        poses.append(poses[-1] @ relative_motions(_trajectory([a], [d], lean_deg=(-1.0) ** k))[0])
    alternating = motion_diagnostics(gt, np.stack(poses))
    assert alternating["direction_error_deg"] == pytest.approx(1.0, abs=1e-3)
    assert alternating["lateral_lean_deg"] == pytest.approx(0.0, abs=1e-3)
    backwards = motion_diagnostics(gt, _trajectory(yaws, steps, lean_deg=179.0))
    assert backwards["lateral_lean_deg"] == pytest.approx(179.0, abs=1e-3)


def test_standing_still_ground_truth_has_no_translation_figures():
    gt = _trajectory(np.zeros(10), np.zeros(10))
    d = motion_diagnostics(gt, gt)
    assert d["yaw_gain"] is None and d["direction_error_deg"] is None and d["step_spread"] is None
    assert d["lateral_lean_deg"] is None and d["vertical_lean_deg"] is None
    assert d["moving_frames"] == 0


def test_shapes_are_checked():
    with pytest.raises(ValueError, match="differ in shape"):
        motion_diagnostics(np.tile(np.eye(4), (5, 1, 1)), np.tile(np.eye(4), (4, 1, 1)))
    with pytest.raises(ValueError, match=r"\(N>=2, 4, 4\)"):
        relative_motions(np.eye(4)[None])
