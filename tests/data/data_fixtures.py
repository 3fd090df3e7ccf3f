"""Builders of tiny datasets in their real on-disk layouts, written into a test's temp dir."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np

# The real KITTI odometry P0 of sequences 04-12 (from the shared sample's calib.txt).
ODOM_P0 = [707.0912, 0.0, 601.8873, 0.0, 0.0, 707.0912, 183.1104, 0.0, 0.0, 0.0, 1.0, 0.0]


def texture(h: int, w: int, seed: int = 0) -> np.ndarray:
    """A smooth random RGB texture (uint8), good for optical flow."""
    rng = np.random.default_rng(seed)
    img = rng.random((h, w, 3)).astype(np.float32)
    img = cv2.GaussianBlur(img, (0, 0), 2.0)
    img = (img - img.min()) / (img.max() - img.min() + 1e-9)
    return (img * 255).astype(np.uint8)


def write_png(path: Path, rgb: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = rgb[:, :, ::-1] if rgb.ndim == 3 else rgb
    assert cv2.imwrite(str(path), np.ascontiguousarray(arr))


def panning_frames(n: int, h: int, w: int, shift: int = 2, seed: int = 0) -> list[np.ndarray]:
    """Frames of a camera panning right over a texture: content moves ``-shift`` px a frame."""
    big = texture(h, w + shift * n + 4, seed)
    return [np.ascontiguousarray(big[:, i * shift : i * shift + w]) for i in range(n)]


def odometry_calib_text(scale: float = 1.0) -> str:
    P = np.array(ODOM_P0).reshape(3, 4)
    P[:2] *= scale
    lines = []
    for i, tx in enumerate([0.0, -379.8145, 45.3, -337.3]):
        Pi = P.copy()
        Pi[0, 3] = tx * scale
        lines.append(f"P{i}: " + " ".join(f"{v:.12e}" for v in Pi.reshape(-1)))
    lines.append("Tr: " + " ".join(["1", "0", "0", "0", "0", "1", "0", "0", "0", "0", "1", "0"]))
    return "\n".join(lines) + "\n"


def straight_poses(n: int, step: float = 0.5) -> np.ndarray:
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 2, 3] = np.arange(n) * step
    return poses


def write_poses(path: Path, poses: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = [" ".join(f"{v:.9e}" for v in p[:3].reshape(-1)) for p in poses]
    path.write_text("\n".join(rows) + "\n")


def make_odometry(
    root: Path,
    sequences: dict[str, int],
    camera: str = "image_2",
    hw: tuple[int, int] = (40, 130),
    poses: bool = True,
    times: bool = True,
    depth: bool = False,
) -> Path:
    """``root/sequences/NN/{camera}/%06d.png`` + calib.txt (+ times.txt, poses/NN.txt, depth/)."""
    h, w = hw
    scale = w / 1226.0
    for k, (seq, n) in enumerate(sequences.items()):
        d = root / "sequences" / seq
        for i, img in enumerate(panning_frames(n, h, w, seed=k)):
            write_png(d / camera / f"{i:06d}.png", img if camera in ("image_2", "image_3") else img[:, :, 1])
            if depth:
                dep = np.full((h, w), (5.0 + i) * 256, dtype=np.uint16)
                dep[0] = 0
                (d / "depth").mkdir(parents=True, exist_ok=True)
                assert cv2.imwrite(str(d / "depth" / f"{i:06d}.png"), dep)
        (d / "calib.txt").write_text(odometry_calib_text(scale))
        if times:
            (d / "times.txt").write_text("".join(f"{0.1 * i:.6e}\n" for i in range(n)))
        if poses:
            write_poses(root / "poses" / f"{seq}.txt", straight_poses(n))
    return root


def make_raw(root: Path, drives: dict[str, int], calib_source: Path, hw: tuple[int, int] = (40, 130)) -> Path:
    """``root/DATE/DRIVE_sync/image_0{2,3}/data/%010d.png`` with the real calib file copied in."""
    h, w = hw
    for k, (drive, n) in enumerate(drives.items()):
        date = drive[:10]
        (root / date).mkdir(parents=True, exist_ok=True)
        shutil.copy(calib_source, root / date / "calib_cam_to_cam.txt")
        for cam in ("image_02", "image_03"):
            base = root / date / f"{drive}_sync" / cam
            for i, img in enumerate(panning_frames(n, h, w, seed=k)):
                write_png(base / "data" / f"{i:010d}.png", img)
            (base / "timestamps.txt").write_text("".join(f"2011-09-26 13:02:25.{i:09d}\n" for i in range(n)))
    return root


def make_cityscapes(
    root: Path, split: str, city: str, snippets: dict[int, range], hw: tuple[int, int] = (64, 128)
) -> Path:
    """leftImg8bit_sequence/SPLIT/CITY/CITY_SEQ_FRAME_leftImg8bit.png + camera/SPLIT/CITY/*_camera.json."""
    h, w = hw
    for seq, frames in snippets.items():
        imgs = panning_frames(len(frames), h, w, seed=seq)
        for f, img in zip(frames, imgs):
            write_png(root / "leftImg8bit_sequence" / split / city / f"{city}_{seq:06d}_{f:06d}_leftImg8bit.png", img)
        cam = root / "camera" / split / city / f"{city}_{seq:06d}_{frames[len(frames) // 2]:06d}_camera.json"
        cam.parent.mkdir(parents=True, exist_ok=True)
        intr = {"fx": 2262.52 * w / 2048, "fy": 2265.30 * w / 2048, "u0": 1096.98 * w / 2048, "v0": 513.137 * w / 2048}
        cam.write_text(json.dumps({"extrinsic": {"baseline": 0.209313}, "intrinsic": intr}))
    return root
