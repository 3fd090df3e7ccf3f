"""Writes synthetic sequences in the KITTI odometry layout.

::

    DIR/world.json                       generation parameters (validates a cached world)
    DIR/poses/NN.txt                     camera-to-world poses, 12 numbers a line (frame 0 = identity)
    DIR/sequences/NN/calib.txt           P0..P3 (P0 = P2 = [K | 0], the rendered camera;
                                         P1 = P3 = a virtual right camera 0.54 m to the right, not rendered)
    DIR/sequences/NN/times.txt           timestamps, 10 Hz
    DIR/sequences/NN/image_2/%06d.png    RGB
    DIR/sequences/NN/depth/%06d.png      exact z-depth, uint16 metres x 256, 0 where there is no surface (sky)

Every file is written atomically (a temporary file renamed over the destination); the
same inputs give byte-identical files. Frames skip the fsync of
:mod:`savo.utils.atomic` (it would cost more than rendering them): a killed run never
leaves a partial frame, and a world counts as complete only once ``world.json`` says so.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from savo.io.kitti import DEPTH_PNG_SCALE
from savo.io.poses import write_kitti_poses
from savo.utils.atomic import atomic_save_image, atomic_write_json, atomic_write_text

#: Bump when the renderer's output changes, so that cached worlds are re-rendered.
SYNTH_VERSION = 2
WORLD_FILE = "world.json"
GENERATOR = "savo.synth"
STEREO_BASELINE = 0.54  # metres, KITTI's; only used for the P1/P3 lines of calib.txt

# The parameters that identify a world (a cache hit needs all of them equal).
WORLD_KEYS = ("generator", "version", "seed", "sequences", "frames", "height", "width")


def sequence_name(index: int) -> str:
    """Two-digit KITTI sequence name: 0 -> '00'."""
    return f"{index:02d}"


def calib_text(K: np.ndarray) -> str:
    """``calib.txt`` content for intrinsics K (3, 3): P0..P3 lines, 12 numbers each."""
    P = np.zeros((3, 4))
    P[:, :3] = K
    right = P.copy()
    right[0, 3] = -K[0, 0] * STEREO_BASELINE  # as KITTI: P = K [I | (-b, 0, 0)]
    lines = [f"P{i}: " + " ".join(f"{x:.12e}" for x in M.ravel()) for i, M in enumerate((P, right, P, right))]
    return "\n".join(lines) + "\n"


def times_text(frames: int, rate: float) -> str:
    return "".join(f"{i / rate:.6e}\n" for i in range(frames))


def world_params(seed: int, sequences: int, frames: int, height: int, width: int) -> dict[str, object]:
    return {
        "generator": GENERATOR,
        "version": SYNTH_VERSION,
        "seed": int(seed),
        "sequences": int(sequences),
        "frames": int(frames),
        "height": int(height),
        "width": int(width),
    }


def write_world_json(root: Path, params: dict[str, object], complete: bool, extra: dict[str, object]) -> None:
    atomic_write_json(Path(root) / WORLD_FILE, {**params, "complete": bool(complete), **extra})


def read_world_json(root: Path) -> dict[str, object] | None:
    """The world.json of ``root`` if it is a savo synthetic world, else None."""
    path = Path(root) / WORLD_FILE
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(info, dict) or info.get("generator") != GENERATOR:
        return None
    return info


def _write_png(path: Path, array: np.ndarray) -> None:
    """(H, W, 3) RGB uint8 or (H, W) uint16 as PNG; temp file + rename, no fsync (one per frame
    would cost more than rendering it; world.json says when a sequence is complete)."""
    atomic_save_image(path, array, fsync=False)


def depth_to_png(depth: np.ndarray) -> np.ndarray:
    """(H, W) metres -> KITTI depth PNG values: uint16 round(depth x 256), 0 where depth <= 0.

    The same encoding as :func:`savo.io.kitti.write_depth_png` (depths beyond 255.996 m clip).
    """
    scaled = np.round(np.asarray(depth, dtype=np.float64) * DEPTH_PNG_SCALE)
    return np.where(depth > 0, np.clip(scaled, 1, 65535), 0).astype(np.uint16)


class SequenceWriter:
    """Writes one sequence: call :meth:`frame` for every frame, then :meth:`finish`."""

    def __init__(self, root: Path, index: int, K: np.ndarray, frames: int, rate: float):
        self.root = Path(root)
        self.name = sequence_name(index)
        self.seq_dir = self.root / "sequences" / self.name
        self.image_dir = self.seq_dir / "image_2"
        self.depth_dir = self.seq_dir / "depth"
        self.image_dir.mkdir(parents=True, exist_ok=True)
        self.depth_dir.mkdir(parents=True, exist_ok=True)
        (self.root / "poses").mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.seq_dir / "calib.txt", calib_text(K))
        atomic_write_text(self.seq_dir / "times.txt", times_text(frames, rate))

    def frame(self, i: int, rgb: np.ndarray, depth: np.ndarray) -> None:
        _write_png(self.image_dir / f"{i:06d}.png", rgb)
        _write_png(self.depth_dir / f"{i:06d}.png", depth_to_png(depth))

    def finish(self, poses: np.ndarray) -> None:
        """Write the poses last: a sequence whose pose file exists is complete."""
        write_kitti_poses(self.root / "poses" / f"{self.name}.txt", poses)


def first_missing_file(root: Path, index: int, frames: int) -> Path | None:
    """The first file of sequence ``index`` that is absent (None when all are there)."""
    root = Path(root)
    name = sequence_name(index)
    seq = root / "sequences" / name
    for p in (root / "poses" / f"{name}.txt", seq / "calib.txt"):
        if not p.is_file():
            return p
    for i in range(frames):
        for sub in ("image_2", "depth"):
            p = seq / sub / f"{i:06d}.png"
            if not p.is_file():
                return p
    return None


def sequence_complete(root: Path, index: int, frames: int) -> bool:
    """Whether every file of sequence ``index`` is present (cheap check, no decoding)."""
    root = Path(root)
    name = sequence_name(index)
    seq = root / "sequences" / name
    if not (root / "poses" / f"{name}.txt").is_file() or not (seq / "calib.txt").is_file():
        return False
    for sub in ("image_2", "depth"):
        if not all((seq / sub / f"{i:06d}.png").is_file() for i in (0, frames - 1)):
            return False
        if sum(1 for p in (seq / sub).glob("*.png")) != frames:
            return False
    return True
