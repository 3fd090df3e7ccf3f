"""KITTI raw, with the Eigen-split training set the field uses.

Layout: ``root/DATE/DATE_drive_NNNN_sync/image_02/data/%010d.png`` (and ``image_03``),
``root/DATE/calib_cam_to_cam.txt`` (K of camera 2 / 3 = left 3x3 of ``P_rect_02`` /
``P_rect_03``), optional ``image_0X/timestamps.txt`` (frame count for ``check-data``).

- Each drive gives two monocular sequences, ``DATE/DRIVE_sync/image_02`` and ``.../image_03``
  (``data.camera`` is an odometry setting and is not used here).
- Training uses every drive except the 28 Eigen test scenes (``splits/test_scenes_eigen.txt``,
  names like ``2011_09_26_drive_0002``).
- Static frames (``splits/static_frames.txt``: ``DATE DRIVE_sync FRAME``, where the car
  stands still) never appear among a clip's frames: a clip that would contain one is
  dropped, rather than removing the frame and joining its neighbours, so every clip keeps
  a uniform time step (the LSTM and the flow see real 10 Hz motion). Applies to both splits.
- Validation: the drives of ``data.val_sequences`` (drive names, with or without
  ``_sync``), else a deterministic ~5% of the non-test drives (evenly spaced in name
  order, at least one when there are two or more); they are removed from training.
  ``data.train_sequences`` restricts training to the listed drives; listing an Eigen test
  scene there is a ConfigError (it would leak the test set into training).
"""

from __future__ import annotations

import functools
import os
import re
from pathlib import Path

import numpy as np

from savo.config import DataConfig
from savo.data.base import SequenceDataset
from savo.errors import ConfigError, DataError
from savo.io.kitti import intrinsics_from_calib, read_image
from savo.io.velodyne import generate_depth_map  # noqa: F401  (re-export: public API)

__all__ = ["KittiRawDataset", "eigen_test_scenes", "static_frames", "SPLITS_DIR", "default_val_drives"]

SPLITS_DIR = Path(__file__).resolve().parent / "splits"
RAW_CAMERAS = ("image_02", "image_03")
_DATE = re.compile(r"^\d{4}_\d{2}_\d{2}$")
_FRAME = re.compile(r"^(\d{10})\.png$")


@functools.lru_cache(maxsize=None)
def eigen_test_scenes(path: str | None = None) -> frozenset[str]:
    """Drive names (``2011_09_26_drive_0002``) of the Eigen test split."""
    p = Path(path) if path else SPLITS_DIR / "test_scenes_eigen.txt"
    return frozenset(line.strip() for line in p.read_text().splitlines() if line.strip())


@functools.lru_cache(maxsize=None)
def static_frames(path: str | None = None) -> dict[str, frozenset[int]]:
    """``{DRIVE_sync: frame ids}`` of the static frames list."""
    p = Path(path) if path else SPLITS_DIR / "static_frames.txt"
    out: dict[str, set[int]] = {}
    for n, line in enumerate(p.read_text().splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 3 or not parts[2].isdigit():
            raise DataError(p, f"line {n}: expected 'DATE DRIVE_sync FRAME', got {line[:60]!r}")
        out.setdefault(parts[1], set()).add(int(parts[2]))
    return {k: frozenset(v) for k, v in out.items()}


def _drive_name(name: str) -> str:
    return name[: -len("_sync")] if name.endswith("_sync") else name


def default_val_drives(drives: list[str], fraction: float = 0.05) -> list[str]:
    """A deterministic, evenly spaced ~``fraction`` of ``drives`` (sorted), >= 1 when there are >= 2."""
    drives = sorted(drives)
    n = len(drives)
    if n < 2:
        return []
    k = max(1, int(round(n * fraction)))
    return [drives[int((i + 0.5) * n / k)] for i in range(k)]


class KittiRawDataset(SequenceDataset):
    kind = "kitti_raw"

    def __init__(self, cfg: DataConfig, split: str = "train", **kwargs):
        if cfg.root is None:
            raise ConfigError(
                "data.root is not set: set data.root=/path/to/kitti_raw (the folder holding 2011_09_26/ ...)"
            )
        self.root = Path(cfg.root).expanduser()
        if not self.root.is_dir():
            raise DataError(self.root, "KITTI raw folder not found (data.root)")
        self._drives = self._find_drives()  # drive name -> (date, drive_sync folder name)
        super().__init__(cfg, split, **kwargs)

    def _find_drives(self) -> dict[str, tuple[str, str]]:
        drives = {}
        for date in sorted(os.listdir(self.root)):
            if not _DATE.match(date) or not (self.root / date).is_dir():
                continue
            for d in sorted(os.listdir(self.root / date)):
                if d.startswith(f"{date}_drive_") and (self.root / date / d).is_dir():
                    drives[_drive_name(d)] = (date, d)
        if not drives:
            raise DataError(self.root, "no KITTI raw drives found (expected DATE/DATE_drive_NNNN_sync/ folders)")
        return drives

    def split_drives(self) -> tuple[list[str], list[str]]:
        """(training drives, validation drives) by the rules of the module docstring."""
        test = eigen_test_scenes()
        present = sorted(self._drives)

        def resolve(names, key):
            out = []
            for name in names:
                d = _drive_name(str(name))
                if d not in self._drives:
                    raise DataError(self.root / d, f"drive {name!r} of data.{key} not found under data.root")
                out.append(d)
            return out

        candidates = [d for d in present if d not in test]
        if self.cfg.val_sequences is not None:
            val = resolve(self.cfg.val_sequences, "val_sequences")
        else:
            val = default_val_drives(candidates)
        if self.cfg.train_sequences is not None:
            train = resolve(self.cfg.train_sequences, "train_sequences")
            leaked = [d for d in train if d in test]
            if leaked:
                raise ConfigError(f"data.train_sequences lists Eigen test scene(s) {', '.join(leaked)}")
            both = sorted(set(train) & set(val))
            if both:
                raise ConfigError(
                    f"drive(s) {', '.join(both)} are in both data.train_sequences and the validation drives"
                )
        else:
            train = [d for d in candidates if d not in set(val)]
        return train, val

    def discover_sequences(self) -> list[str]:
        train, val = self.split_drives()
        seqs = []
        for d in train if self.split == "train" else val:
            date, folder = self._drives[d]
            for cam in RAW_CAMERAS:
                if (self.root / date / folder / cam).is_dir():
                    seqs.append(f"{date}/{folder}/{cam}")
        return seqs

    # hooks ------------------------------------------------------------------
    def sequence_path(self, seq: str) -> Path:
        return self.root / seq

    def image_path(self, seq: str, frame: int) -> Path:
        return self.root / seq / "data" / f"{frame:010d}.png"

    def calib_path(self, seq: str) -> Path:
        return self.root / seq.split("/")[0] / "calib_cam_to_cam.txt"

    def list_frames(self, seq: str) -> list[int]:
        try:
            names = os.listdir(self.root / seq / "data")
        except OSError:
            return []
        return sorted(int(m.group(1)) for m in map(_FRAME.match, names) if m)

    def excluded_frames(self, seq: str) -> set[int]:
        return set(static_frames().get(seq.split("/")[1], ()))

    def load_image(self, seq: str, frame: int) -> np.ndarray:
        return read_image(self.image_path(seq, frame))

    def intrinsics(self, seq: str) -> np.ndarray:
        cam = seq.rsplit("/", 1)[1]  # image_02 -> P_rect_02
        return intrinsics_from_calib(self.calib_path(seq), "image_" + cam[-1])

    def expected_frame_count(self, seq: str) -> tuple[int, Path] | None:
        p = self.root / seq / "timestamps.txt"
        if not p.is_file():
            return None
        try:
            n = sum(1 for line in p.read_text().splitlines() if line.strip())
        except OSError as e:
            raise DataError(p, f"cannot read timestamps ({e})") from None
        return n, p
