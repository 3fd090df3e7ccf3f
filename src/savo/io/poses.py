"""Trajectory files: KITTI (12 numbers a line), indexed KITTI (frame index + 12) and TUM.

Every pose is a 4x4 camera-to-world transform (KITTI: of camera 0 in the frame of
camera 0 at time 0). Formats, detected per file from the number of columns:

- KITTI: ``r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz`` (row-major 3x4), line i is frame i.
- indexed KITTI: ``frame r11 ... tz`` (13 numbers); only the listed frames exist.
- TUM: ``timestamp tx ty tz qx qy qz qw`` (8 numbers); lines starting with ``#`` are comments.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from savo.errors import DataError
from savo.utils.atomic import atomic_write_text


@dataclass
class Trajectory:
    poses: np.ndarray  # (N, 4, 4) float64 camera-to-world
    indices: np.ndarray  # (N,) int64 frame indices (0..N-1 for plain KITTI files)
    timestamps: np.ndarray | None = None  # (N,) float64 seconds (TUM files)
    format: str = "kitti"  # kitti | kitti_indexed | tum

    def __len__(self) -> int:
        return len(self.poses)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions in TUM order (qx, qy, qz, qw) -> (..., 3, 3) rotations."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations -> (..., 4) unit quaternions (qx, qy, qz, qw) with qw >= 0."""
    R = np.asarray(R, dtype=np.float64)
    flat = R.reshape(-1, 3, 3)
    out = np.empty((len(flat), 4))
    for i, m in enumerate(flat):
        # Shepperd's method: pivot on the largest of the four squared components.
        tr = np.trace(m)
        cands = np.array([tr, m[0, 0], m[1, 1], m[2, 2]])
        k = int(np.argmax(cands))
        if k == 0:
            s = 2.0 * np.sqrt(max(tr + 1.0, 1e-300))
            q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
        elif k == 1:
            s = 2.0 * np.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 1e-300))
            q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
        elif k == 2:
            s = 2.0 * np.sqrt(max(1.0 + m[1, 1] - m[0, 0] - m[2, 2], 1e-300))
            q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
        else:
            s = 2.0 * np.sqrt(max(1.0 + m[2, 2] - m[0, 0] - m[1, 1], 1e-300))
            q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
        q = np.asarray(q)
        out[i] = q * (1.0 if q[3] >= 0 else -1.0) / np.linalg.norm(q)
    return out.reshape(R.shape[:-2] + (4,))


def read_trajectory(path: str | Path) -> Trajectory:
    """Read a KITTI, indexed-KITTI or TUM trajectory; a malformed line names the file and line."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "trajectory file not found")
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(path, f"cannot read trajectory ({e})") from None
    rows: list[list[float]] = []
    line_numbers: list[int] = []
    ncols = None
    for n, line in enumerate(lines, start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.replace(",", " ").split()
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise DataError(path, f"line {n}: not a list of numbers: {s[:60]!r}") from None
        if len(vals) not in (8, 12, 13):
            raise DataError(
                path, f"line {n}: {len(vals)} numbers; expected 12 (KITTI), 13 (index + KITTI) or 8 (TUM)"
            )
        if ncols is None:
            ncols = len(vals)
        elif len(vals) != ncols:
            raise DataError(path, f"line {n}: {len(vals)} numbers where earlier lines have {ncols}")
        if not np.all(np.isfinite(vals)):
            raise DataError(path, f"line {n}: contains NaN or infinity")
        rows.append(vals)
        line_numbers.append(n)
    if not rows:
        raise DataError(path, "trajectory file holds no poses")
    a = np.asarray(rows, dtype=np.float64)
    N = len(a)
    poses = np.tile(np.eye(4), (N, 1, 1))
    timestamps = None
    if ncols == 12:
        poses[:, :3, :] = a.reshape(N, 3, 4)
        indices = np.arange(N, dtype=np.int64)
        fmt = "kitti"
    elif ncols == 13:
        if not np.all(a[:, 0] == np.round(a[:, 0])) or np.any(a[:, 0] < 0):
            bad = int(np.argmax((a[:, 0] != np.round(a[:, 0])) | (a[:, 0] < 0)))
            raise DataError(path, f"line {line_numbers[bad]}: the first number must be a frame index")
        indices = a[:, 0].astype(np.int64)
        if np.any(np.diff(indices) <= 0):
            bad = int(np.argmax(np.diff(indices) <= 0)) + 1
            raise DataError(path, f"line {line_numbers[bad]}: frame indices must increase")
        poses[:, :3, :] = a[:, 1:].reshape(N, 3, 4)
        fmt = "kitti_indexed"
    else:
        timestamps = a[:, 0]
        norms = np.linalg.norm(a[:, 4:8], axis=1)
        if np.any(norms < 1e-9):
            bad = int(np.argmax(norms < 1e-9))
            raise DataError(path, f"line {line_numbers[bad]}: the quaternion qx qy qz qw is zero, not a rotation")
        poses[:, :3, 3] = a[:, 1:4]
        poses[:, :3, :3] = quaternion_to_matrix(a[:, 4:8])
        indices = np.arange(N, dtype=np.int64)
        fmt = "tum"
    if fmt != "tum":
        _check_rotations(path, poses[:, :3, :3], line_numbers)
    return Trajectory(poses=poses, indices=indices, timestamps=timestamps, format=fmt)


#: Largest ``|R^T R - I|`` entry accepted as a rotation: far above the rounding of printed
#: poses (KITTI's 6 decimals: ~1e-6) or float32 accumulation, far below any scaled,
#: sheared or garbled matrix.
ROTATION_TOLERANCE = 1e-3


def _check_rotations(path: Path, R: np.ndarray, line_numbers: list[int]) -> None:
    """DataError naming the first line whose 3x3 block is not a rotation (orthonormal, det +1)."""
    err = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bad = (err > ROTATION_TOLERANCE) | (det < 0)
    if bad.any():
        i = int(np.argmax(bad))
        what = "a reflection (det -1)" if err[i] <= ROTATION_TOLERANCE else f"R^T R is off the identity by {err[i]:.3g}"
        raise DataError(
            path,
            f"line {line_numbers[i]}: the rotation part is not a rotation matrix ({what}, det {det[i]:.4g}; "
            f"{int(bad.sum())} such line(s)); expected row-major 3x4 [R | t] poses",
        )


def read_kitti_poses(path: str | Path) -> np.ndarray:
    """(N, 4, 4) camera-to-world poses of a KITTI pose file (12 numbers a line)."""
    traj = read_trajectory(path)
    if traj.format != "kitti":
        raise DataError(path, f"expected a KITTI pose file (12 numbers a line), found {traj.format} format")
    return traj.poses


def _check_poses(poses: np.ndarray) -> np.ndarray:
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] not in ((4, 4), (3, 4)):
        raise ValueError(f"poses must be (N,4,4) or (N,3,4), got {poses.shape}")
    return poses


def write_kitti_poses(path: str | Path, poses: np.ndarray, indices: np.ndarray | None = None) -> None:
    """Write KITTI lines (with a leading frame index when ``indices`` is given), atomically."""
    poses = _check_poses(poses)
    rows = poses[:, :3, :].reshape(len(poses), 12)
    lines = []
    for i, r in enumerate(rows):
        nums = " ".join(f"{v:.9e}" for v in r)
        lines.append(nums if indices is None else f"{int(indices[i])} {nums}")
    atomic_write_text(path, "\n".join(lines) + "\n")


def write_tum(path: str | Path, poses: np.ndarray, timestamps: np.ndarray) -> None:
    """Write TUM lines ``t tx ty tz qx qy qz qw``, atomically."""
    poses = _check_poses(poses)
    timestamps = np.asarray(timestamps, dtype=np.float64)
    if len(timestamps) != len(poses):
        raise ValueError(f"{len(timestamps)} timestamps for {len(poses)} poses")
    q = matrix_to_quaternion(poses[:, :3, :3])
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for t, T, qq in zip(timestamps, poses, q):
        lines.append(" ".join(f"{v:.9f}" for v in (t, *T[:3, 3], *qq)))
    atomic_write_text(path, "\n".join(lines) + "\n")
