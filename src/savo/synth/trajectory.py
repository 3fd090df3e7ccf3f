"""Camera motion of the synthetic car: KITTI-like driving along the street's centreline.

The car is simulated at 10 Hz: it follows a target speed (redrawn every few seconds,
5-13.5 m/s, lowered before curves so lateral acceleration stays under 2.5 m/s^2) with
bounded acceleration and braking, and now and then brakes to a standstill for a few
frames. It drives in its lane with a slow lateral wander; yaw follows the path, and the
camera pitches and rolls slightly (road bumps as a function of the distance driven, nose
dip when braking, lean in curves). The camera is 1.65 m above the road, as in KITTI.

Poses are camera-to-map 4x4 transforms in the generator's map frame (x right/z forward
at the start, y down, road at y = 0); the writer re-expresses them relative to frame 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from savo.synth.scene import Centreline, StreetStyle

FRAME_RATE = 10.0  # Hz, as KITTI
CAMERA_HEIGHT = 1.65  # metres above the road, as KITTI
MAX_SPEED = 13.5  # m/s: at most 1.35 m per frame
MAX_ACCEL = 2.0  # m/s^2
MAX_BRAKE = 3.0  # m/s^2
MAX_LATERAL_ACCEL = 2.5  # m/s^2 in curves
STOP_PROBABILITY = 1.0 / 200.0  # per frame while cruising


@dataclass
class CarPath:
    """Where the camera is at each frame."""

    s: np.ndarray  # (N,) distance along the centreline, metres
    speed: np.ndarray  # (N,) m/s
    poses: np.ndarray  # (N, 4, 4) camera-to-map

    def __len__(self) -> int:
        return len(self.s)


def _rot_x(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _rot_y(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _rot_z(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def plan_speeds(rng: np.random.Generator, centreline: Centreline, frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Simulate the car's longitudinal motion -> s (N,), speed (N,), acceleration (N,)."""
    dt = 1.0 / FRAME_RATE
    s = np.zeros(frames)
    speed = np.zeros(frames)
    accel = np.zeros(frames)
    v = float(rng.uniform(5.0, 12.0))
    target = float(rng.uniform(5.0, MAX_SPEED))
    next_change = int(rng.integers(30, 100))
    state, hold = "cruise", 0
    pos = 0.0
    look = np.arange(0.0, 30.0, 1.0)
    for t in range(frames):
        s[t], speed[t] = pos, v
        if state == "cruise":
            if t >= 20 and rng.random() < STOP_PROBABILITY:
                state = "braking"
            elif t >= next_change:
                target = float(rng.uniform(5.0, MAX_SPEED))
                next_change = t + int(rng.integers(30, 100))
        if state == "braking" and v == 0.0:
            state, hold = "stopped", int(rng.integers(5, 25))
        if state == "stopped":
            hold -= 1
            if hold <= 0:
                state = "cruise"
                target = float(rng.uniform(5.0, MAX_SPEED))
                next_change = t + int(rng.integers(30, 100))
        goal = 0.0 if state in ("braking", "stopped") else target
        # Slow down ahead of curves: v^2 kappa <= MAX_LATERAL_ACCEL over the next 30 m.
        kappa = np.abs(centreline.sample(pos + look)[2]).max()
        goal = min(goal, np.sqrt(MAX_LATERAL_ACCEL / max(kappa, 1e-6)))
        a = float(np.clip((goal - v) / dt, -MAX_BRAKE, MAX_ACCEL))
        v_next = max(v + a * dt, 0.0)
        if v_next < 0.05 and goal == 0.0:
            v_next = 0.0
        accel[t] = (v_next - v) / dt
        pos += 0.5 * (v + v_next) * dt
        v = v_next
    return s, speed, accel


def plan_path(rng: np.random.Generator, centreline: Centreline, style: StreetStyle, frames: int) -> CarPath:
    """The camera poses (camera-to-map) of ``frames`` frames of driving along ``centreline``."""
    two_pi = 2.0 * np.pi
    # A fixed number of draws first, so that the start of the path does not depend on its length.
    a1, l1, p1 = rng.uniform(0.05, 0.2), rng.uniform(60.0, 150.0), rng.uniform(0, two_pi)
    a2, l2, p2 = rng.uniform(0.02, 0.06), rng.uniform(15.0, 40.0), rng.uniform(0, two_pi)
    b1, lb, pb = rng.uniform(0.002, 0.005), rng.uniform(6.0, 14.0), rng.uniform(0, two_pi)
    b2, lr, pr = rng.uniform(0.001, 0.004), rng.uniform(8.0, 20.0), rng.uniform(0, two_pi)
    pitch0, roll0 = rng.uniform(-0.005, 0.005), rng.uniform(-0.005, 0.005)
    h1, lh, ph = rng.uniform(0.003, 0.01), rng.uniform(5.0, 11.0), rng.uniform(0, two_pi)
    s, speed, accel = plan_speeds(rng, centreline, frames)
    # Lateral wander in the lane and the yaw it implies (everything a function of s, so
    # the camera is perfectly still while the car stands).
    d = style.lane_offset + a1 * np.sin(two_pi * s / l1 + p1) + a2 * np.sin(two_pi * s / l2 + p2)
    dd = a1 * two_pi / l1 * np.cos(two_pi * s / l1 + p1) + a2 * two_pi / l2 * np.cos(two_pi * s / l2 + p2)
    xz, heading, kappa = centreline.sample(s)
    yaw = heading + np.arctan(dd)
    # Small pitch and roll: mount bias, bumps, nose dip when braking, lean in curves.
    pitch = pitch0 + b1 * np.sin(two_pi * s / lb + pb) + 0.002 * accel
    roll = roll0 + b2 * np.sin(two_pi * s / lr + pr) + 0.003 * speed**2 * kappa
    bump = h1 * np.sin(two_pi * s / lh + ph)
    normal = np.stack([np.cos(heading), -np.sin(heading)], -1)
    pos_xz = xz + d[:, None] * normal
    poses = np.tile(np.eye(4), (frames, 1, 1))
    poses[:, :3, :3] = _rot_y(yaw) @ _rot_x(pitch) @ _rot_z(roll)
    poses[:, 0, 3] = pos_xz[:, 0]
    poses[:, 1, 3] = -(CAMERA_HEIGHT + bump)
    poses[:, 2, 3] = pos_xz[:, 1]
    return CarPath(s=s, speed=speed, poses=poses)
