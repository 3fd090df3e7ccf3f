"""Your own video: a folder of images (``data.kind: folder``) or a video file (``video``).

``data.root`` is the folder (its image files, sorted in natural order: ``2.png`` before
``10.png``) or the video file; either is one sequence whose frame ids are 0, 1, ...

A video is decoded on demand: a clip seeks (``CAP_PROP_POS_FRAMES``) to its first frame
and reads the following frames in one pass, so memory does not grow with the video's
length. OpenCV's FFmpeg backend seeks frame-accurately for common containers; the frame
count is the container's (``savo check-data`` decodes every frame and reports a count
that does not hold).

Intrinsics, at the native resolution of the frames:

- ``data.calib``: a KITTI calibration file (``P2`` / ``P_rect_02``, else ``P0`` /
  ``P_rect_00``) or a plain text file of 9 numbers (K, row-major) or 12 numbers (a 3x4 P);
- or ``data.fx`` (``data.fy`` defaults to fx; ``data.cx`` / ``data.cy`` to the image centre
  ``(w-1)/2``, ``(h-1)/2``);
- neither: a ConfigError saying what to set. Both: a ConfigError too (which one is meant?).

``data.geometry_targets``: a file of the geometric stage's targets for these frames
(:mod:`savo.data.targets`, written by ``savo adapt``): each clip carries them.

Validation split: the last ``max(10%, one clip)`` frames are held out when the sequence is
at least two clips long; a shorter one serves all its frames to both splits (there is no
held-out part then; ``check-data`` warns).
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from savo.config import DataConfig
from savo.data.base import SequenceDataset
from savo.data.flow_cache import source_signature
from savo.errors import ConfigError, DataError
from savo.io.camera_file import CameraFile, read_camera_file
from savo.io.kitti import read_image

__all__ = ["ImageFolderDataset", "VideoDataset", "read_intrinsics_file", "read_camera", "check_video_file", "IMAGE_EXTENSIONS"]

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm", ".tif", ".tiff", ".webp")


def _natural_key(name: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def read_intrinsics_file(path: str | Path) -> np.ndarray:
    """(3, 3) K of a calibration file (:func:`savo.io.camera_file.read_camera_file`: a KITTI
    calib file (P2, else P0, or K), an OpenCV / ROS YAML file, or 9 (K) / 12 (P) numbers).

    A P2 line that is there but malformed is an error (P0 is used only when P2 is absent)."""
    return read_camera(path).K


def read_camera(path: str | Path) -> CameraFile:
    """K, lens distortion and image size of a calibration file (data.calib, ``--calib``)."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise DataError(path, "calibration file (data.calib) not found")
    return read_camera_file(path)


def check_video_file(path: str | Path) -> None:
    """DataError for a file that cannot be a video: empty, or plain text (a video named
    ``.mp4`` that is really a text file, an HTML error page saved by a download)."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError as e:
        raise DataError(path, f"cannot read video ({e.strerror or e})") from None
    if not head:
        raise DataError(path, "empty file (0 bytes), not a video")
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError as e:
        if e.start < len(head) - 3:  # not just a character cut at the end of the block
            return
        text = head[: e.start].decode("utf-8")
    if "\x00" not in text and all(c.isprintable() or c in "\r\n\t" for c in text):
        raise DataError(path, f"a text file, not a video (it starts with {text.strip()[:40]!r})")


class _SingleSequence(SequenceDataset):
    """Shared parts: one sequence, intrinsics from data.calib or data.fx/fy/cx/cy."""

    def __init__(self, cfg: DataConfig, split: str = "train", **kwargs):
        has_manual = any(v is not None for v in (cfg.fx, cfg.fy, cfg.cx, cfg.cy))
        if cfg.calib is None and cfg.fx is None:
            extra = " (data.fy/cx/cy need data.fx too)" if has_manual else ""
            raise ConfigError(
                f"data.kind={self.kind} needs camera intrinsics: set data.calib=FILE (KITTI calib or 3x3 K) "
                f"or data.fx=FOCAL_PX (and optionally data.fy, data.cx, data.cy) at the native resolution{extra}"
            )
        if cfg.calib is not None and has_manual:
            raise ConfigError("set either data.calib or data.fx/fy/cx/cy, not both")
        self._all_ids: list[int] = []
        if cfg.geometry_targets:
            from savo.data.targets import GeometricTargets

            self.targets = GeometricTargets(cfg.geometry_targets, cfg.geometry_targets_units)
        super().__init__(cfg, split, **kwargs)

    def native_size(self) -> tuple[int, int]:
        raise NotImplementedError

    def _undistorted(self, image: np.ndarray) -> np.ndarray:
        """A native frame through the pinhole camera, where data.calib gives lens distortion
        (:mod:`savo.geometry.lens`: the same K, so view synthesis warps a pinhole image)."""
        if self.cfg.calib is None:
            return image
        if getattr(self, "_lens_maps", None) is None:
            from savo.geometry.lens import check_distortion, undistortion_maps  # lazy: OpenCV

            camera = read_camera(self.cfg.calib)
            maps = False
            if camera.distortion is not None:
                hw = image.shape[:2]
                try:
                    check_distortion(camera.K, camera.distortion, hw)
                except ValueError as e:
                    raise DataError(self.cfg.calib, str(e)) from None
                maps = undistortion_maps(camera.K, camera.distortion, hw)
            self._lens_maps = maps
        if self._lens_maps is False:
            return image
        from savo.geometry.lens import undistort_image

        return undistort_image(image, self._lens_maps)

    def intrinsics(self, seq: str) -> np.ndarray:
        c = self.cfg
        if c.calib is not None:
            return read_intrinsics_file(c.calib)
        h, w = self.native_size()
        fx = float(c.fx)
        fy = float(c.fy) if c.fy is not None else fx
        cx = float(c.cx) if c.cx is not None else (w - 1) / 2.0
        cy = float(c.cy) if c.cy is not None else (h - 1) / 2.0
        if fx <= 0 or fy <= 0:
            raise ConfigError(f"data.fx and data.fy must be positive, got {fx}, {fy}")
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    def _first_held_out(self, n: int) -> int | None:
        """The last ``max(10 %, one clip)`` of ``n`` frames are held out: the first of them,
        None where ``n`` is too short to hold frames out (under two clips)."""
        span = (self.seq_len - 1) * self.frame_step + 1 + self.frame_step
        n_val = max(span, math.ceil(0.1 * n))
        return None if n < 2 * span or n - n_val < span else n - n_val

    def split_ids(self, n: int) -> list[int]:
        start = self._first_held_out(n)
        self.held_out = start is not None
        if start is None:
            return list(range(n))
        return list(range(start)) if self.split == "train" else list(range(start, n))

    def list_frames(self, seq: str) -> list[int]:
        return self.split_ids(len(self._all_ids))

    @property
    def held_out_start(self) -> int | None:
        """The first frame held out of training (an index into the folder's files or the
        video's frames), None where the input is too short to hold frames out."""
        return self._first_held_out(len(self._all_ids))


class ImageFolderDataset(_SingleSequence):
    kind = "folder"

    def __init__(self, cfg: DataConfig, split: str = "train", **kwargs):
        if cfg.root is None:
            raise ConfigError("data.root is not set: set data.root=/path/to/image_folder")
        self.root = Path(cfg.root).expanduser()
        if not self.root.is_dir():
            raise DataError(self.root, "image folder not found (data.root)")
        self.files = sorted(
            (p.name for p in self.root.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS and p.is_file()),
            key=_natural_key,
        )
        if not self.files:
            raise DataError(self.root, f"no image files ({', '.join(IMAGE_EXTENSIONS)}) in this folder")
        self._size: tuple[int, int] | None = None
        super().__init__(cfg, split, **kwargs)

    def discover_sequences(self) -> list[str]:
        self._all_ids = list(range(len(self.files)))
        return [self.root.name or "folder"]

    def sequence_path(self, seq: str) -> Path:
        return self.root

    def image_path(self, seq: str, frame: int) -> Path:
        return self.root / self.files[frame]

    def load_image(self, seq: str, frame: int) -> np.ndarray:
        return self._undistorted(read_image(self.image_path(seq, frame)))

    def native_size(self) -> tuple[int, int]:
        if self._size is None:
            self._size = self.load_image(self.sequences[0], 0).shape[:2]
        return self._size


class VideoDataset(_SingleSequence):
    kind = "video"
    sequential_reads = True  # frames come from one decoder: read them in order

    def __init__(self, cfg: DataConfig, split: str = "train", **kwargs):
        if cfg.root is None:
            raise ConfigError("data.root is not set: set data.root=/path/to/video.mp4")
        self.root = Path(cfg.root).expanduser()
        if not self.root.is_file():
            raise DataError(self.root, "video file not found (data.root)")
        check_video_file(self.root)
        self._cap = None
        self._cap_pid = -1
        self._pos = -1  # index of the frame the next read() returns
        cap = self._open()
        import cv2

        self.frame_count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self._size = (int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)), int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)))
        if self.frame_count <= 0 or min(self._size) <= 0:
            raise DataError(self.root, "the video reports no frames or no frame size (unsupported container?)")
        super().__init__(cfg, split, **kwargs)

    def _open(self):
        import cv2

        # A forked DataLoader worker inherits the parent's reader, whose file offset it
        # would share: each process opens its own.
        if self._cap is None or self._cap_pid != os.getpid():
            cap = cv2.VideoCapture(str(self.root))
            if not cap.isOpened():
                raise DataError(self.root, "cannot open the video (not a video or unsupported codec)")
            self._cap, self._pos, self._cap_pid = cap, 0, os.getpid()
        return self._cap

    def __getstate__(self) -> dict:
        state = super().__getstate__()
        state["_cap"], state["_pos"] = None, -1
        return state

    def discover_sequences(self) -> list[str]:
        self._all_ids = list(range(self.frame_count))
        return [self.root.stem]

    def sequence_path(self, seq: str) -> Path:
        return self.root

    def frame_name(self, seq: str, frame: int) -> str:
        return f"{self.root} frame {frame}"

    def pair_signature(self, seq: str, prev_id: int, next_id: int) -> str:
        return source_signature(self.root)

    def native_size(self) -> tuple[int, int]:
        return self._size

    def load_image(self, seq: str, frame: int) -> np.ndarray:
        return self.load_frames(seq, [frame])[0]

    def load_frames(self, seq: str, frames: list[int]) -> list[np.ndarray]:
        import cv2

        cap = self._open()
        out = []
        for fid in frames:
            if fid < self._pos or fid > self._pos + 16:  # backwards or far: seek
                cap.set(cv2.CAP_PROP_POS_FRAMES, fid)
                self._pos = fid
            while self._pos < fid:  # a short skip forward: decode-and-drop is cheaper
                if not cap.grab():
                    raise DataError(
                        self.root, f"cannot decode frame {self._pos} (the video reports {self.frame_count})"
                    )
                self._pos += 1
            ok, bgr = cap.read()
            if not ok or bgr is None:
                self._pos = -1
                self._cap = None
                raise DataError(self.root, f"cannot decode frame {fid} (the video reports {self.frame_count} frames)")
            self._pos += 1
            out.append(self._undistorted(np.ascontiguousarray(bgr[:, :, ::-1])))
        return out
