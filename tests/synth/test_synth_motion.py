"""Camera motion of the synthetic car: KITTI-like speeds, turns, stops, small pitch and roll."""

from __future__ import annotations

import numpy as np

from savo.synth import make_sequence


def _yaw_pitch_roll(poses):
    R = poses[:, :3, :3]
    yaw = np.arctan2(R[:, 0, 2], R[:, 2, 2])
    pitch = np.arcsin(np.clip(-R[:, 1, 2], -1, 1))
    roll = np.arctan2(R[:, 1, 0], R[:, 1, 1])
    return yaw, pitch, roll


def test_motion_statistics_over_long_sequences():
    stops = 0
    for seed in range(3):
        seq = make_sequence(seed, 0, 500)
        poses = seq.poses
        step = np.diff(poses[:, :3, 3], axis=0)
        # Forward displacement in the camera frame of the earlier frame.
        forward = np.einsum("nij,ni->nj", poses[:-1, :3, :3], step)[:, 2]
        assert forward.min() >= -1e-9 and np.linalg.norm(step, axis=1).max() <= 1.5
        moving = forward > 0.05
        assert np.median(forward[moving]) > 0.5
        yaw, pitch, roll = _yaw_pitch_roll(poses)
        assert np.ptp(np.unwrap(yaw)) > np.deg2rad(20)  # at least one turn
        assert np.abs(np.diff(np.unwrap(yaw))).max() < np.deg2rad(5)  # smooth
        assert np.abs(pitch).max() < np.deg2rad(2) and np.abs(roll).max() < np.deg2rad(2)
        height = -seq.path.poses[:, 1, 3]  # generator's map frame: road at y = 0, y down
        assert np.abs(height - 1.65).max() < 0.02  # KITTI's camera height, small bumps
        stops += int(np.any(np.linalg.norm(step, axis=1) < 1e-6))
    assert stops >= 1  # occasional standstills
