"""The Eigen-split depth benchmark: its test list and the ``gt_depths.npz`` ground truth.

The depth benchmark of Table 1 compares predictions with sparse depth maps obtained by
projecting each velodyne scan of KITTI raw into the rectified colour camera; the reader and
the projection rules (the community's, kept exactly) are in :mod:`savo.io.velodyne`, and
re-exported here (``load_velodyne_points``, ``project_velodyne_to_depth``,
``generate_depth_map``, ``generate_depth_map_object``). This module adds the Eigen test-file
lists (:func:`read_eigen_test_files`, :func:`split_file`) and the community's
``gt_depths.npz`` files (:func:`export_gt_depths`, :func:`save_gt_depths`, :func:`load_gt_depths`).
"""

from __future__ import annotations

import pickle
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from savo.errors import ArgumentError, DataError
from savo.io.velodyne import (  # re-exported: the reader used to live here
    generate_depth_map,
    generate_depth_map_object,
    load_velodyne_points,
    project_velodyne_to_depth,
)
from savo.utils.atomic import atomic_open

__all__ = [
    "EigenTestFrame",
    "load_velodyne_points",
    "project_velodyne_to_depth",
    "generate_depth_map",
    "generate_depth_map_object",
    "read_eigen_test_files",
    "split_file",
    "export_gt_depths",
    "save_gt_depths",
    "load_gt_depths",
]

SPLITS_DIR = Path(__file__).resolve().parents[1] / "data" / "splits"
#: ``--split`` names and the test-file lists they read (in ``savo/data/splits``).
SPLIT_FILES = {"eigen": "test_files_eigen.txt"}


# --------------------------------------------------------------------------- Eigen split


@dataclass(frozen=True)
class EigenTestFrame:
    """One line of a test-file list: ``date/drive``, frame number and camera (2 or 3)."""

    date: str
    drive: str
    frame: int
    cam: int = 2

    def velodyne_path(self, kitti_raw: Path) -> Path:
        return Path(kitti_raw) / self.date / self.drive / "velodyne_points" / "data" / f"{self.frame:010d}.bin"

    def image_path(self, kitti_raw: Path, ext: str = ".png") -> Path:
        return Path(kitti_raw) / self.date / self.drive / f"image_0{self.cam}" / "data" / f"{self.frame:010d}{ext}"


def split_file(split: str) -> Path:
    """The test-file list of a named split (``eigen``) shipped in ``savo/data/splits``."""
    if split not in SPLIT_FILES:
        raise ArgumentError(f"unknown split {split!r}; known: {', '.join(SPLIT_FILES)}")
    path = SPLITS_DIR / SPLIT_FILES[split]
    if not path.is_file():
        raise DataError(path, f"split list of {split!r} is missing from the installation")
    return path


def read_eigen_test_files(path: str | Path) -> list[EigenTestFrame]:
    """Parse a test-file list in either community layout.

    - Monodepth2: ``2011_09_26/2011_09_26_drive_0002_sync 0000000069 l`` (``l``/``r``);
    - SfMLearner: ``2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png``.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "test-file list not found")
    frames: list[EigenTestFrame] = []
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split()
        try:
            if len(parts) in (2, 3):
                date, drive = parts[0].strip("/").split("/")[:2]
                frame = int(parts[1])
                side = parts[2] if len(parts) == 3 else "l"
                if side not in ("l", "r"):
                    raise ValueError(side)
                cam = 2 if side == "l" else 3
            elif len(parts) == 1:
                bits = parts[0].strip("/").split("/")
                date, drive, image_dir, frame_name = bits[0], bits[1], bits[2], bits[-1]
                cam = {"image_02": 2, "image_03": 3}[image_dir]
                frame = int(Path(frame_name).stem)
            else:
                raise ValueError(s)
        except (ValueError, IndexError, KeyError):
            raise DataError(
                path,
                f"line {n}: expected 'DATE/DRIVE FRAME l|r' or 'DATE/DRIVE/image_02/data/FRAME.png', got {s[:80]!r}",
            ) from None
        frames.append(EigenTestFrame(date, drive, frame, cam))
    if not frames:
        raise DataError(path, "test-file list is empty")
    return frames


def export_gt_depths(
    kitti_raw: str | Path,
    frames: Sequence[EigenTestFrame],
    vel_depth: bool = False,
    progress: Callable[[Iterable], Iterable] | None = None,
) -> list[np.ndarray]:
    """Project the velodyne scan of every test frame into its camera.

    All files are checked first: a missing calibration or scan raises one DataError that
    names them (up to 10, and how many in all), before any work is done.
    ``progress`` wraps the frame iterator (e.g. ``tqdm``).
    """
    kitti_raw = Path(kitti_raw)
    if not kitti_raw.is_dir():
        raise DataError(kitti_raw, "KITTI raw folder not found")
    missing: list[str] = []
    for calib in sorted({kitti_raw / f.date for f in frames}):
        for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt"):
            if not (calib / name).is_file():
                missing.append(str(calib / name))
    missing += [str(f.velodyne_path(kitti_raw)) for f in frames if not f.velodyne_path(kitti_raw).is_file()]
    if missing:
        shown = "\n  ".join(missing[:10])
        more = f"\n  ... and {len(missing) - 10} more" if len(missing) > 10 else ""
        raise DataError(kitti_raw, f"{len(missing)} file(s) of the split are missing:\n  {shown}{more}")
    it: Iterable[EigenTestFrame] = frames if progress is None else progress(frames)
    return [generate_depth_map(kitti_raw / f.date, f.velodyne_path(kitti_raw), f.cam, vel_depth) for f in it]


def save_gt_depths(path: str | Path, depths: Sequence[np.ndarray]) -> None:
    """Write depth maps as the community's ``gt_depths.npz``: key ``data``, atomically.

    Maps of one size are stacked into (N, H, W) float32; maps of different sizes (the Eigen
    split spans five calibration days with four image sizes) go into an object array.
    """
    depths = [np.asarray(d, dtype=np.float32) for d in depths]
    if len({d.shape for d in depths}) == 1:
        data = np.stack(depths)
    else:
        data = np.empty(len(depths), dtype=object)
        for i, d in enumerate(depths):
            data[i] = d
    with atomic_open(path, "wb") as f:
        np.savez_compressed(f, data=data)


def load_gt_depths(path: str | Path) -> list[np.ndarray]:
    """Read a ``gt_depths.npz`` (key ``data``; stacked or object array) as a list of (H, W) maps.

    Object arrays need pickle: only load ground-truth files you trust.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "ground-truth depth file not found")
    try:
        with np.load(path, allow_pickle=True, encoding="latin1") as npz:
            if "data" not in npz.files:
                raise DataError(path, f"no 'data' array in the file (keys: {', '.join(npz.files) or 'none'})")
            data = npz["data"]
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, pickle.UnpicklingError) as e:
        raise DataError(path, f"cannot read ground-truth depths ({e})") from None
    maps = [np.asarray(d, dtype=np.float32) for d in data]
    for i, d in enumerate(maps):
        if d.ndim != 2:
            raise DataError(path, f"map {i} has shape {d.shape}, expected (H, W)")
    return maps
