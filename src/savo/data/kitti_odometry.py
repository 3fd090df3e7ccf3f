"""KITTI odometry: ``root/sequences/NN/<camera>/%06d.png``, ``root/sequences/NN/calib.txt``,
optional ``root/poses/NN.txt`` and ``root/sequences/NN/times.txt``.

``data.camera`` picks the camera folder (``image_2`` colour left by default; ``image_0`` /
``image_1`` grey, replicated to 3 channels; ``image_3``); K is the left 3x3 block of the
matching ``P0`` .. ``P3`` of ``calib.txt``. Default split: sequences 00-08 train, 09-10
validation (the usual held-out pair), of those present under ``root``; an explicit
``data.train_sequences`` / ``data.val_sequences`` list must exist entirely.

Poses (``poses/NN.txt``) are KITTI's camera-0 camera-to-world poses; they are returned
as they are for every camera (the field's practice: the offset of camera 2 from camera 0
is a fixed 6 cm translation). The split has ``poses_gt`` only when every one of its
sequences has a pose file, so batches stay uniform.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from savo.config import DataConfig
from savo.data.base import SequenceDataset
from savo.errors import ConfigError, DataError
from savo.io.kitti import intrinsics_from_calib, read_image, read_times
from savo.io.poses import read_kitti_poses

__all__ = ["KittiOdometryDataset", "ODOMETRY_TRAIN", "ODOMETRY_VAL", "CAMERAS"]

ODOMETRY_TRAIN = [f"{i:02d}" for i in range(9)]
ODOMETRY_VAL = ["09", "10"]
CAMERAS = ("image_0", "image_1", "image_2", "image_3")
_FRAME = re.compile(r"^(\d{6})\.png$")


def _list_ids(folder: Path, pattern: re.Pattern = _FRAME) -> list[int]:
    try:
        names = os.listdir(folder)
    except OSError:
        return []
    return sorted(int(m.group(1)) for m in map(pattern.match, names) if m)


class KittiOdometryDataset(SequenceDataset):
    kind = "kitti_odometry"

    def __init__(self, cfg: DataConfig, split: str = "train", **kwargs):
        if cfg.root is None:
            raise ConfigError(
                "data.root is not set: set data.root=/path/to/kitti_odometry (the folder holding sequences/)"
            )
        self.root = Path(cfg.root).expanduser()
        self.camera = cfg.camera
        if self.camera not in CAMERAS:
            raise ConfigError(f"data.camera must be one of {', '.join(CAMERAS)}, got {self.camera!r}")
        if not (self.root / "sequences").is_dir():
            raise DataError(self.root / "sequences", "folder not found; data.root must hold sequences/NN/")
        self.missing_sequences: list[str] = []  # of the default split, not present under root
        super().__init__(cfg, split, **kwargs)
        self.has_poses = bool(self.sequences) and all(self.pose_path(s).is_file() for s in self.sequences)

    # split ------------------------------------------------------------------
    def available_sequences(self) -> list[str]:
        return sorted(p.name for p in (self.root / "sequences").iterdir() if p.is_dir())

    def default_split(self, split: str, available: list[str]) -> list[str]:
        return ODOMETRY_TRAIN if split == "train" else ODOMETRY_VAL

    def discover_sequences(self) -> list[str]:
        split = self.split
        available = self.available_sequences()
        chosen = self.cfg.train_sequences if split == "train" else self.cfg.val_sequences
        if chosen is not None:
            chosen = [self._normalise(s) for s in chosen]
            missing = [s for s in chosen if s not in available]
            if missing:
                raise DataError(
                    self.root / "sequences" / missing[0],
                    f"sequence(s) {', '.join(missing)} of data.{split}_sequences not found "
                    f"(present: {', '.join(available) or 'none'})",
                )
            return chosen
        wanted = self.default_split(split, available)
        self.missing_sequences = [s for s in wanted if s not in available]
        return [s for s in wanted if s in available]

    @staticmethod
    def _normalise(name) -> str:
        s = str(name)
        return f"{int(s):02d}" if s.isdigit() and len(s) < 2 else s

    # hooks ------------------------------------------------------------------
    def sequence_path(self, seq: str) -> Path:
        return self.root / "sequences" / seq

    def image_dir(self, seq: str) -> Path:
        return self.sequence_path(seq) / self.camera

    def image_path(self, seq: str, frame: int) -> Path:
        return self.image_dir(seq) / f"{frame:06d}.png"

    def calib_path(self, seq: str) -> Path:
        return self.sequence_path(seq) / "calib.txt"

    def pose_path(self, seq: str) -> Path:
        return self.root / "poses" / f"{seq}.txt"

    def list_frames(self, seq: str) -> list[int]:
        return _list_ids(self.image_dir(seq))

    def load_image(self, seq: str, frame: int) -> np.ndarray:
        return read_image(self.image_path(seq, frame))

    def intrinsics(self, seq: str) -> np.ndarray:
        return intrinsics_from_calib(self.calib_path(seq), self.camera)

    def load_poses(self, seq: str) -> np.ndarray:
        return read_kitti_poses(self.pose_path(seq))

    def expected_frame_count(self, seq: str) -> tuple[int, Path] | None:
        p = self.sequence_path(seq) / "times.txt"
        if not p.is_file():
            return None
        return len(read_times(p)), p

    def cache_identity(self) -> dict:
        return {**super().cache_identity(), "camera": self.camera}
