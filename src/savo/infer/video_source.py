"""Frames for online inference, from a video file or a folder of images.

:func:`open_source` returns a :class:`FrameSource`: iterate it for ``Frame(index, name,
image)`` with ``image`` an (H, W, 3) uint8 RGB array at native resolution, in stream
order. ``index`` counts the frames yielded (0, 1, 2, ...), ``name`` says where the frame
came from (the file name, or ``video.mp4#17``) for messages and the summary.

- **Folder**: every file with an image suffix (:data:`IMAGE_SUFFIXES`, case-insensitive)
  directly inside it, in *natural* name order (``2.png`` before ``10.png``; KITTI's
  zero-padded names sort the same either way). Other files are ignored; a folder with no
  image is an error. The frame rate is not known: :data:`DEFAULT_FOLDER_FPS` (10 Hz, KITTI's)
  unless given.
- **Video**: anything OpenCV's FFmpeg backend decodes. The frame rate is the container's
  (``CAP_PROP_FPS``), or 10 Hz when it does not say.

Errors a user can cause raise :class:`savo.errors.SavoError` / ``DataError`` naming the
file: a missing path, an empty folder, a video OpenCV cannot open or that holds no frame,
an unreadable image in the middle of a folder, frames of another size than the first,
a grey image in a folder of colour ones (or the reverse; told by the file header), an
empty or plain-text file given as a video. 16-bit images are read scaled to 8 bits.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from savo.data.folder import IMAGE_EXTENSIONS, check_video_file
from savo.errors import ArgumentError, DataError
from savo.io.kitti import image_colour, read_image

__all__ = ["Frame", "FrameSource", "open_source", "check_video_file", "IMAGE_SUFFIXES", "DEFAULT_FOLDER_FPS"]

#: Suffixes of image files (shared with the ``folder`` training dataset, so both see the same frames).
IMAGE_SUFFIXES = IMAGE_EXTENSIONS
#: Frame rate assumed for image folders (KITTI records at 10 Hz).
DEFAULT_FOLDER_FPS = 10.0


@dataclass
class Frame:
    index: int  # position in the stream (0-based, after any --max-frames cut)
    name: str  # file name, or "video#frame"
    image: np.ndarray  # (H, W, 3) uint8 RGB, native resolution


def _natural_key(name: str) -> list:
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", name)]


class FrameSource:
    """An iterable of :class:`Frame` with ``fps``, ``kind`` (``folder`` | ``video``) and ``path``.

    ``len()`` is the number of frames when known in advance (folders; videos whose
    container states a frame count, which may be approximate), else it raises TypeError;
    use :attr:`expected_frames` (None when unknown) instead.
    """

    def __init__(self, path: Path, kind: str, fps: float, files: list[Path] | None, max_frames: int | None):
        self.path = path
        self.kind = kind
        self.fps = float(fps)
        self._files = files
        self.max_frames = max_frames
        self.expected_frames: int | None = None
        if files is not None:
            self.expected_frames = len(files) if max_frames is None else min(len(files), max_frames)

    def __len__(self) -> int:
        if self.expected_frames is None:
            raise TypeError("frame count of this source is not known in advance")
        return self.expected_frames

    def __iter__(self) -> Iterator[Frame]:
        frames = self._iter_folder() if self.kind == "folder" else self._iter_video()
        first_hw = None
        for frame in frames:
            hw = frame.image.shape[:2]
            if first_hw is None:
                first_hw = hw
            elif hw != first_hw:
                raise DataError(
                    self.path / frame.name if self.kind == "folder" else self.path,
                    f"frame {frame.name} is {hw[1]}x{hw[0]} but the stream started at {first_hw[1]}x{first_hw[0]}; "
                    "all frames of one stream must have the same size",
                )
            yield frame

    def _iter_folder(self) -> Iterator[Frame]:
        first: tuple[str, str] | None = None  # (colour kind, file name) of the first frame that says
        for i, f in enumerate(self._files[: self.expected_frames]):
            kind = image_colour(f)
            if kind is not None:
                if first is None:
                    first = (kind, f.name)
                elif kind != first[0]:
                    raise DataError(
                        f,
                        f"{kind} image in a stream that started with {first[0]} ones ({first[1]}); "
                        "all frames of one stream must be colour or all grey",
                    )
            yield Frame(i, f.name, read_image(f))  # DataError names an unreadable file

    def _iter_video(self) -> Iterator[Frame]:
        import cv2

        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            raise DataError(self.path, "cannot open video (not a video file, or a codec OpenCV lacks)")
        try:
            i = 0
            while self.max_frames is None or i < self.max_frames:
                ok, bgr = cap.read()
                if not ok or bgr is None:
                    break
                if bgr.ndim == 2:
                    bgr = cv2.cvtColor(bgr, cv2.COLOR_GRAY2BGR)
                yield Frame(i, f"{self.path.name}#{i}", np.ascontiguousarray(bgr[:, :, ::-1]))
                i += 1
            if i == 0:
                raise DataError(self.path, "video holds no decodable frame")
        finally:
            cap.release()


def open_source(path: str | Path, max_frames: int | None = None, fps: float | None = None) -> FrameSource:
    """Open a folder of images or a video file as a stream of frames.

    Args:
        path: folder or video file.
        max_frames: stop after this many frames (None: all).
        fps: frame rate to report (timestamps of the TUM trajectory); None: the video's own,
            or :data:`DEFAULT_FOLDER_FPS` for folders.
    Raises:
        DataError: missing path, folder without images, video that cannot be opened.
        ArgumentError: ``max_frames`` below 1, ``fps`` not a positive number.
    """
    path = Path(path)
    if max_frames is not None and max_frames < 1:
        raise ArgumentError(f"--max-frames must be at least 1, got {max_frames}")
    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise ArgumentError(f"fps must be a positive number, got {fps}")
    if not path.exists():
        raise DataError(path, "input not found (expected a folder of images or a video file)")
    if path.is_dir():
        files = sorted(
            (p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()),
            key=lambda p: _natural_key(p.name),
        )
        if not files:
            raise DataError(path, f"folder holds no image ({', '.join(IMAGE_SUFFIXES)})")
        return FrameSource(path, "folder", fps or DEFAULT_FOLDER_FPS, files, max_frames)

    import cv2

    check_video_file(path)
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise DataError(path, "cannot open video (not a video file, or a codec OpenCV lacks)")
        video_fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        ok, first = cap.read()
        if not ok or first is None:
            raise DataError(path, "video holds no frames (or none OpenCV can decode)")
    finally:
        cap.release()
    if not (math.isfinite(video_fps) and 0 < video_fps < 1000):
        video_fps = DEFAULT_FOLDER_FPS
    source = FrameSource(path, "video", fps or video_fps, None, max_frames)
    if count > 0:
        source.expected_frames = count if max_frames is None else min(count, max_frames)
    return source
