"""Cityscapes video snippets (``leftImg8bit_sequence``), for the paper's CS pre-training.

Layout: ``root/leftImg8bit_sequence/SPLIT/CITY/CITY_SEQ_FRAME_leftImg8bit.png`` (30-frame
snippets; one sequence per ``(SPLIT, CITY, SEQ)``, id ``SPLIT/CITY/CITY_SEQ``) and
``root/camera/SPLIT/CITY/CITY_SEQ_FRAME_camera.json`` with
``"intrinsic": {"fx", "fy", "u0", "v0"}`` (Cityscapes ships one per snippet, for its
annotated frame; any file of the snippet is used).

The car bonnet and the ego-vehicle's logo fill the bottom of every frame, so, as
SfMLearner does, only the top 75% of the rows are kept (2048x1024 -> 2048x768) before
resizing. Cropping rows off the bottom moves no pixel, so K is unchanged by it.

Splits: ``SPLIT`` folders; train = ``train``, val = ``val`` by default.
``data.train_sequences`` / ``data.val_sequences`` list entries ``SPLIT`` or ``SPLIT/CITY``
(e.g. ``[train, test]`` to pre-train on more snippets).
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np

from savo.config import DataConfig
from savo.data.base import SequenceDataset
from savo.errors import ConfigError, DataError
from savo.io.kitti import read_image

__all__ = ["CityscapesDataset", "KEEP_TOP_FRACTION"]

KEEP_TOP_FRACTION = 0.75
_NAME = re.compile(r"^(.+)_(\d{6})_(\d{6})_leftImg8bit\.png$")


class CityscapesDataset(SequenceDataset):
    kind = "cityscapes"

    def __init__(self, cfg: DataConfig, split: str = "train", **kwargs):
        if cfg.root is None:
            raise ConfigError(
                "data.root is not set: set data.root=/path/to/cityscapes (the folder holding leftImg8bit_sequence/)"
            )
        self.root = Path(cfg.root).expanduser()
        self.image_root = self.root / "leftImg8bit_sequence"
        if not self.image_root.is_dir():
            raise DataError(self.image_root, "folder not found; data.root must hold leftImg8bit_sequence/SPLIT/CITY/")
        self._index: dict[str, dict[int, str]] = {}  # sequence -> frame -> file name
        super().__init__(cfg, split, **kwargs)

    def discover_sequences(self) -> list[str]:
        chosen = self.cfg.train_sequences if self.split == "train" else self.cfg.val_sequences
        entries = [str(e) for e in chosen] if chosen is not None else [self.split]
        seqs = []
        for entry in entries:
            parts = entry.strip("/").split("/")
            folder = self.image_root.joinpath(*parts)
            if len(parts) > 2 or not folder.is_dir():
                raise DataError(folder, f"Cityscapes split/city {entry!r} of data.{self.split}_sequences not found")
            cities = [folder] if len(parts) == 2 else sorted(p for p in folder.iterdir() if p.is_dir())
            for city_dir in cities:
                split_name, city = city_dir.parent.name, city_dir.name
                for name in sorted(os.listdir(city_dir)):
                    m = _NAME.match(name)
                    if not m:
                        continue
                    seq = f"{split_name}/{city}/{m.group(1)}_{m.group(2)}"
                    self._index.setdefault(seq, {})[int(m.group(3))] = name
        seqs = sorted(self._index)
        return seqs

    def sequence_path(self, seq: str) -> Path:
        split, city, prefix = seq.split("/")
        return self.image_root / split / city / f"{prefix}_*"

    def image_path(self, seq: str, frame: int) -> Path:
        split, city, prefix = seq.split("/")
        name = self._index.get(seq, {}).get(frame, f"{prefix}_{frame:06d}_leftImg8bit.png")
        return self.image_root / split / city / name

    def list_frames(self, seq: str) -> list[int]:
        return sorted(self._index.get(seq, {}))

    def load_image(self, seq: str, frame: int) -> np.ndarray:
        img = read_image(self.image_path(seq, frame))
        keep = int(round(img.shape[0] * KEEP_TOP_FRACTION))
        return np.ascontiguousarray(img[:keep])

    def camera_path(self, seq: str) -> Path:
        split, city, prefix = seq.split("/")
        folder = self.root / "camera" / split / city
        try:
            names = sorted(n for n in os.listdir(folder) if n.startswith(prefix + "_") and n.endswith("_camera.json"))
        except OSError:
            names = []
        if not names:
            raise DataError(folder / f"{prefix}_*_camera.json", "camera file not found")
        return folder / names[0]

    def intrinsics(self, seq: str) -> np.ndarray:
        p = self.camera_path(seq)
        try:
            intr = json.loads(p.read_text())["intrinsic"]
            fx, fy, u0, v0 = (float(intr[k]) for k in ("fx", "fy", "u0", "v0"))
        except (OSError, UnicodeDecodeError) as e:
            raise DataError(p, f"cannot read camera file ({e})") from None
        except (ValueError, KeyError, TypeError) as e:
            raise DataError(
                p, f"malformed camera file: needs intrinsic.fx, fy, u0, v0 ({type(e).__name__}: {e})"
            ) from None
        if not (fx > 0 and fy > 0 and np.isfinite([u0, v0]).all()):
            raise DataError(p, f"implausible intrinsics fx={fx} fy={fy} u0={u0} v0={v0}")
        return np.array([[fx, 0.0, u0], [0.0, fy, v0], [0.0, 0.0, 1.0]])
