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

- **Live**: a camera (``0``, ``/dev/video0``: kind ``camera``) or a stream URL OpenCV's
  FFmpeg backend opens (``rtsp://``, ``http(s)://``, ``udp://``, ...: kind ``stream``). The
  frame rate is the source's when it states a plausible one, else the one given, else 10 Hz
  (``fps_from`` says which). A read that waits ``read_timeout`` seconds for a frame ends the
  stream (FFmpeg's read timeout; the source is then ``stalled``).

:meth:`FrameSource.stream` is the iteration ``savo infer`` uses: it can start at a source
position (``--resume``) and yields a :class:`Skip` for an unreadable file in a folder instead
of raising; :attr:`FrameSource.end` says how the stream ended (``complete``, ``max_frames``,
``truncated``: a video that ended before the frame count its container states, ``stalled`` /
``closed``: a live source), with :attr:`FrameSource.end_detail` the message.
"""

from __future__ import annotations

import logging
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from savo.data.folder import IMAGE_EXTENSIONS, check_video_file
from savo.errors import ArgumentError, DataError
from savo.io.kitti import image_colour, read_image

__all__ = [
    "Frame", "Skip", "FrameSource", "open_source", "check_video_file", "live_kind", "IMAGE_SUFFIXES", "DEFAULT_FOLDER_FPS",
]

log = logging.getLogger(__name__)

#: Suffixes of image files (shared with the ``folder`` training dataset, so both see the same frames).
IMAGE_SUFFIXES = IMAGE_EXTENSIONS
#: Frame rate assumed for image folders (KITTI records at 10 Hz).
DEFAULT_FOLDER_FPS = 10.0
#: Seconds a live source may go without a frame before the stream is taken as stalled.
DEFAULT_READ_TIMEOUT = 10.0
#: URL schemes handed to OpenCV's FFmpeg backend as live streams.
STREAM_SCHEMES = ("rtsp", "rtsps", "rtmp", "http", "https", "udp", "tcp", "srt", "rtp")


@dataclass
class Frame:
    index: int  # position in the stream (0-based, after any --max-frames cut)
    name: str  # file name, or "video#frame"
    image: np.ndarray  # (H, W, 3) uint8 RGB, native resolution
    source_index: int = -1  # position in the input (file number, video frame); -1: same as index

    def __post_init__(self):
        if self.source_index < 0:
            self.source_index = self.index


@dataclass
class Skip:
    """An input frame :meth:`FrameSource.stream` could not deliver (it goes on after it)."""

    source_index: int
    name: str
    reason: str  # "unreadable"
    detail: str


def live_kind(spec: str | Path) -> str | None:
    """``camera`` for a device index (``0``; unless a file or folder of that name exists) or
    ``/dev/videoN``, ``stream`` for a URL of :data:`STREAM_SCHEMES`, None for anything else
    (a file or folder path)."""
    text = str(spec)
    if (text.isdigit() and not Path(text).exists()) or re.fullmatch(r"/dev/video\d+", text):
        return "camera"
    scheme = text.split("://", 1)[0].lower() if "://" in text else ""
    return "stream" if scheme in STREAM_SCHEMES else None


def _natural_key(name: str) -> list:
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", name)]


class FrameSource:
    """An iterable of :class:`Frame` with ``fps``, ``kind`` (``folder`` | ``video`` | ``camera``
    | ``stream``) and ``path``.

    ``len()`` is the number of frames when known in advance (folders; videos whose
    container states a frame count, which may be approximate), else it raises TypeError;
    use :attr:`expected_frames` (None when unknown) instead. ``spec`` is the input as given
    (a path, a device index or a URL); ``fps_from`` says where ``fps`` came from.
    """

    def __init__(self, path: Path, kind: str, fps: float, files: list[Path] | None, max_frames: int | None,
                 spec: str | None = None, read_timeout: float = DEFAULT_READ_TIMEOUT, fps_from: str = "given"):
        self.path = path
        self.kind = kind
        self.fps = float(fps)
        self.fps_from = fps_from
        self.spec = str(path) if spec is None else spec
        self.read_timeout = float(read_timeout)
        self._files = files
        self.max_frames = max_frames
        self.expected_frames: int | None = None
        self.container_frames: int | None = None  # a video's stated frame count
        self.end: str | None = None
        self.end_detail: str | None = None
        if files is not None:
            self.expected_frames = len(files) if max_frames is None else min(len(files), max_frames)

    @property
    def live(self) -> bool:
        """A camera or a network stream: it cannot be rewound, its length is not known."""
        return self.kind in ("camera", "stream")

    def __len__(self) -> int:
        if self.expected_frames is None:
            raise TypeError("frame count of this source is not known in advance")
        return self.expected_frames

    def __iter__(self) -> Iterator[Frame]:
        """Every frame; an unreadable file in a folder raises its DataError."""
        return (f for f in self._checked(self._frames(0, skip_unreadable=False)) if isinstance(f, Frame))

    def stream(self, start: int = 0) -> Iterator[Frame | Skip]:
        """Frames from source position ``start`` on (a live source has no positions: it starts
        now), with a :class:`Skip` for each unreadable folder file; :attr:`end` is set when
        it ends. Frames of another size than the first (or grey among colour) raise DataError."""
        return self._checked(self._frames(start, skip_unreadable=True))

    def _frames(self, start: int, skip_unreadable: bool) -> Iterator[Frame | Skip]:
        if self.kind == "folder":
            return self._iter_folder(start, skip_unreadable)
        return self._iter_capture(start)

    def _checked(self, frames: Iterator[Frame | Skip]) -> Iterator[Frame | Skip]:
        first_hw = None
        for frame in frames:
            if isinstance(frame, Frame):
                hw = frame.image.shape[:2]
                if first_hw is None:
                    first_hw = hw
                elif hw != first_hw:
                    raise DataError(
                        self.path / frame.name if self.kind == "folder" else self.spec,
                        f"frame {frame.name} is {hw[1]}x{hw[0]} but the stream started at {first_hw[1]}x{first_hw[0]}; "
                        "all frames of one stream must have the same size",
                    )
            yield frame

    def _ended(self, end: str, detail: str | None = None) -> None:
        self.end, self.end_detail = end, detail
        if detail and end not in ("complete", "max_frames"):
            log.warning("%s: %s", self.spec, detail)

    def _iter_folder(self, start: int, skip_unreadable: bool) -> Iterator[Frame | Skip]:
        first: tuple[str, str] | None = None  # (colour kind, file name) of the first frame that says
        stop = self.expected_frames
        for i in range(start, stop):
            f = self._files[i]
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
            try:
                image = read_image(f)
            except DataError as e:
                if not skip_unreadable:
                    raise
                yield Skip(i, f.name, "unreadable", f"{e.problem}; skipped")
                continue
            yield Frame(i, f.name, image)
        self._ended("max_frames" if stop < len(self._files) else "complete")

    def _open_capture(self):
        import cv2

        if self.kind == "camera":
            device = int(self.spec) if self.spec.isdigit() else self.spec
            cap = cv2.VideoCapture(device)
            what = f"cannot open camera {self.spec} (no such device, or in use by another program)"
        elif self.kind == "stream":
            ms = int(1000 * self.read_timeout)
            cap = cv2.VideoCapture(
                self.spec, cv2.CAP_FFMPEG, [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, ms]
            )
            what = "cannot open the stream (unreachable, refused, or a format OpenCV's FFmpeg cannot read)"
        else:
            cap = cv2.VideoCapture(str(self.path))
            what = "cannot open video (not a video file, or a codec OpenCV lacks)"
        if not cap.isOpened():
            cap.release()
            raise DataError(self.spec, what)
        return cap

    def _iter_capture(self, start: int) -> Iterator[Frame | Skip]:
        import cv2

        cap = self._open_capture()
        try:
            position = 0
            if not self.live:
                while position < start and cap.grab():  # resume: pass the frames done without decoding
                    position += 1
            i = 0
            last_read = 0.0  # FFmpeg's timeout may fire inside the read before the failing one
            while self.max_frames is None or position < self.max_frames:
                t0 = time.monotonic()
                ok, bgr = cap.read()
                waited = time.monotonic() - t0
                if not ok or bgr is None:
                    self._end_of_capture(position, max(waited, last_read))
                    break
                last_read = waited
                if bgr.ndim == 2:
                    bgr = cv2.cvtColor(bgr, cv2.COLOR_GRAY2BGR)
                name = f"{self.path.name}#{position}" if not self.live else f"{self.kind}#{position}"
                yield Frame(i, name, np.ascontiguousarray(bgr[:, :, ::-1]), source_index=position)
                i += 1
                position += 1
            else:
                self._ended("max_frames")
            if position == 0:
                raise DataError(self.spec, "video holds no decodable frame" if not self.live else "the source sent no frame")
        finally:
            cap.release()

    def _end_of_capture(self, position: int, waited: float) -> None:
        """Say how a video or live source ended at ``position`` (no frame after it)."""
        if self.live:
            if waited >= 0.8 * self.read_timeout:
                self._ended("stalled", f"no frame for {waited:.1f} s after {position} frames: the stream stalled; ended")
            else:
                self._ended("closed", f"the source closed the stream after {position} frames; ended")
        elif self.container_frames and position < self.container_frames - 1:
            self._ended(
                "truncated",
                f"the video ended after {position} decodable frames of the {self.container_frames} its container "
                "states (a truncated file?); the frames before stay written",
            )
        else:
            self._ended("complete")


def open_source(
    path: str | Path, max_frames: int | None = None, fps: float | None = None, read_timeout: float = DEFAULT_READ_TIMEOUT
) -> FrameSource:
    """Open a folder of images, a video file, a camera or a stream URL as a stream of frames.

    Args:
        path: folder, video file, camera (``0``, ``/dev/video0``) or URL (:func:`live_kind`).
        max_frames: stop after this many frames (None: all).
        fps: frame rate to report (timestamps of the TUM trajectory); None: the video's or
            the live source's own, or :data:`DEFAULT_FOLDER_FPS`.
        read_timeout: seconds a live source may take to open or to send the next frame.
    Raises:
        DataError: missing path, folder without images, video, camera or stream that cannot
            be opened.
        ArgumentError: ``max_frames`` below 1, ``fps`` or ``read_timeout`` not a positive number.
    """
    if max_frames is not None and max_frames < 1:
        raise ArgumentError(f"--max-frames must be at least 1, got {max_frames}")
    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise ArgumentError(f"fps must be a positive number, got {fps}")
    if not (math.isfinite(read_timeout) and read_timeout > 0):
        raise ArgumentError(f"--read-timeout must be a positive number of seconds, got {read_timeout}")
    kind = live_kind(path)
    if kind is not None:
        return _open_live(str(path), kind, max_frames, fps, read_timeout)
    path = Path(path)
    if not path.exists():
        raise DataError(path, "input not found (expected a folder of images, a video file, a camera or a stream URL)")
    if path.is_dir():
        files = sorted(
            (p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()),
            key=lambda p: _natural_key(p.name),
        )
        if not files:
            raise DataError(path, f"folder holds no image ({', '.join(IMAGE_SUFFIXES)})")
        return FrameSource(path, "folder", fps or DEFAULT_FOLDER_FPS, files, max_frames,
                           fps_from="given" if fps else "default")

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
    source = FrameSource(path, "video", _pick_fps(fps, video_fps), None, max_frames, fps_from=_fps_from(fps, video_fps))
    if count > 0:
        source.container_frames = count
        source.expected_frames = count if max_frames is None else min(count, max_frames)
    return source


def _plausible(fps: float) -> bool:
    return math.isfinite(fps) and 0 < fps < 1000


def _pick_fps(given: float | None, stated: float) -> float:
    """The frame rate of a capture: the one given, else the source's when plausible, else 10 Hz."""
    return given or (stated if _plausible(stated) else DEFAULT_FOLDER_FPS)


def _fps_from(given: float | None, stated: float) -> str:
    return "given" if given else ("source" if _plausible(stated) else "default")


def _open_live(spec: str, kind: str, max_frames: int | None, fps: float | None, read_timeout: float) -> FrameSource:
    """A camera or stream source, checked to open (the frame rate read from it)."""
    import cv2

    source = FrameSource(Path(spec), kind, DEFAULT_FOLDER_FPS, None, max_frames, spec=spec, read_timeout=read_timeout)
    cap = source._open_capture()
    try:
        stated = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    finally:
        cap.release()
    source.fps, source.fps_from = _pick_fps(fps, stated), _fps_from(fps, stated)
    return source
