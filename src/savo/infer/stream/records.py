"""Append-only line files of a ``savo infer`` stream: nothing lost when the run is stopped.

``savo infer`` writes three files as the frames finish (the layout is in
:mod:`savo.infer.stream.writers`):

- ``frames.jsonl``: one JSON object a line (:func:`frame_record`, :func:`skip_record`):
  each frame done (output index, source, pose source, inliers, ms timings, the 12 numbers
  of its model-unit pose) and each input frame skipped (why). It is the record of the run
  that ``--resume`` continues from.
- ``trajectory_kitti.txt`` / ``trajectory_tum.txt``: one pose a line (:func:`kitti_line`,
  :func:`tum_line`), the formats of :func:`savo.io.poses.write_kitti_poses` / ``write_tum``.

**No torn line.** :class:`AppendLog` writes each complete line with one ``os.write`` to a
file opened ``O_APPEND``: a process killed (SIGKILL included) between two writes leaves
whole lines, and the kernel keeps what was written (``fsync`` every ``fsync_every`` lines
and at close guards against a power cut too). Should a line still end without its newline
(a power cut mid-write, a full disk), :func:`iter_records` drops it with a warning and
:meth:`AppendLog.open` truncates it away before appending.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from savo.errors import DataError

__all__ = ["AppendLog", "read_records", "iter_records", "frame_record", "skip_record", "kitti_line", "tum_line"]

log = logging.getLogger(__name__)

#: Header line of the TUM trajectory (as :func:`savo.io.poses.write_tum`).
TUM_HEADER = "# timestamp tx ty tz qx qy qz qw"


def iter_records(path: str | Path) -> Iterator[dict[str, Any]]:
    """The JSON objects of ``frames.jsonl`` one at a time (memory does not grow with the
    file); a torn last line (no newline: a write cut short) is dropped with a warning, a garbled
    line before it is a DataError naming its number. A missing file: nothing."""
    path = Path(path)
    try:
        f = open(path, "rb")
    except FileNotFoundError:
        return
    except OSError as e:
        raise DataError(path, f"cannot read ({e.strerror or e})") from None
    with f:
        for n, raw in enumerate(f, 1):
            if not raw.endswith(b"\n"):
                log.warning("%s: dropped a torn last line (%d bytes without a newline; a write cut short)", path, len(raw))
                return
            try:
                rec = json.loads(raw)
            except ValueError:
                raise DataError(path, f"line {n} is not a JSON record (damaged file?)") from None
            if not isinstance(rec, dict) or "source_index" not in rec:
                raise DataError(path, f"line {n} is not a frame record of savo infer")
            yield rec


def read_records(path: str | Path) -> list[dict[str, Any]]:
    """:func:`iter_records` as a list (for short runs and tests)."""
    return list(iter_records(path))


class AppendLog:
    """A text file appended one complete line at a time (see the module docstring).

    Args:
        path: the file.
        keep_lines: lines of an existing file to keep (``None``: start empty; ``k``: the
            file is cut after its first ``k`` complete lines, a torn tail included).
        header: a first line written when the file starts empty (not counted in ``keep_lines``).
        fsync_every: ``os.fsync`` after this many lines (and at :meth:`close`).
    """

    def __init__(self, path: str | Path, keep_lines: int | None = None, header: str | None = None, fsync_every: int = 100):
        self.path = Path(path)
        self.fsync_every = max(1, int(fsync_every))
        self._unsynced = 0
        keep = self._kept_bytes(keep_lines, header)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
            os.ftruncate(self._fd, keep)
        except OSError as e:
            raise DataError(self.path, f"cannot write ({e.strerror or e})") from None
        if keep == 0 and header is not None:
            self.write(header)

    def _kept_bytes(self, keep_lines: int | None, header: str | None) -> int:
        """Bytes of the existing file that stay: its header and first ``keep_lines`` lines."""
        if not keep_lines or not self.path.is_file():
            return 0
        kept = lines = 0
        with open(self.path, "rb") as f:
            for n, raw in enumerate(f):
                if not raw.endswith(b"\n"):
                    break
                kept += len(raw)
                if n == 0 and header is not None and raw == header.encode() + b"\n":
                    continue
                lines += 1
                if lines == keep_lines:
                    return kept
        raise DataError(self.path, f"holds {lines} complete lines, fewer than the {keep_lines} to keep")

    def write(self, line: str) -> None:
        """Append ``line`` (no newline in it) and its newline with one ``os.write``."""
        data = (line + "\n").encode("utf-8")
        try:
            written = os.write(self._fd, data)
            if written != len(data):  # a full disk mid-line: the torn tail is cut away on resume
                raise OSError(28, "No space left on device")
        except OSError as e:
            raise DataError(self.path, f"cannot append a line ({e.strerror or e}); the lines before it are kept") from None
        self._unsynced += 1
        if self._unsynced >= self.fsync_every:
            self.sync()

    def sync(self) -> None:
        if self._unsynced:
            try:
                os.fsync(self._fd)
            except OSError as e:
                raise DataError(self.path, f"cannot sync ({e.strerror or e})") from None
            self._unsynced = 0

    def close(self) -> None:
        if self._fd is not None:
            try:
                self.sync()
            finally:
                os.close(self._fd)
                self._fd = None


def kitti_line(pose: np.ndarray) -> str:
    """One KITTI line: the row-major 3x4 of the camera-to-world ``pose`` (as write_kitti_poses)."""
    return " ".join(f"{v:.9e}" for v in np.asarray(pose, dtype=np.float64)[:3, :].reshape(-1))


def tum_line(timestamp: float, pose: np.ndarray) -> str:
    """One TUM line ``t tx ty tz qx qy qz qw`` (as write_tum)."""
    from savo.io.poses import matrix_to_quaternion

    T = np.asarray(pose, dtype=np.float64)
    q = matrix_to_quaternion(T[None, :3, :3])[0]
    return " ".join(f"{v:.9f}" for v in (timestamp, *T[:3, 3], *q))


def frame_record(index: int, source_index: int, name: str, result, pose: np.ndarray, timestamp: float,
                 ms: dict[str, float]) -> dict[str, Any]:
    """The ``frames.jsonl`` line of one frame done: ``frame`` (output index, the depth map's
    number), ``source_index`` / ``source`` (where it came from), ``t`` (TUM timestamp, s),
    ``pose_source``, ``length_source`` and ``inliers`` (:class:`~savo.infer.engine.odometry.FrameResult`),
    ``depth`` (where the written map came from: ``source``, ``coverage``, ``scale`` and
    ``scale_source`` of :class:`~savo.infer.engine.depth_stage.DepthFrame`), ``ms`` (stage
    timings) and ``pose`` (12 numbers, as the engine gave them, exact).
    ``savo infer`` adds ``wall_s``: seconds since this run (or this resume) started."""
    return {
        "frame": int(index),
        "source_index": int(source_index),
        "source": name,
        "t": float(timestamp),
        "pose_source": result.pose_source,
        "length_source": result.length_source,
        "inliers": int(result.inliers),
        "depth": {
            "source": result.depth_source,
            "coverage": round(float(result.depth_coverage), 4),
            "scale": float(result.depth_factor),
            "scale_source": result.depth_scale_source,
        },
        "ms": {k: round(float(v), 3) for k, v in ms.items()},
        "pose": [float(v) for v in np.asarray(pose, dtype=np.float64)[:3, :].reshape(-1)],
    }


def skip_record(source_index: int, name: str, reason: str, detail: str) -> dict[str, Any]:
    """The ``frames.jsonl`` line of an input frame skipped: ``skipped`` is the reason
    (``unreadable``, ``duplicate``, ``blank``), ``detail`` the message."""
    return {"source_index": int(source_index), "source": name, "skipped": reason, "detail": detail}


def dumps(record: dict[str, Any]) -> str:
    """One line of JSON (no newline inside)."""
    return json.dumps(record, separators=(",", ":"), allow_nan=False)
