"""The state of a ``savo infer`` run kept on disk as it goes: stop signals, the per-frame
files, and where ``--resume`` picks up.

- :class:`StopSignals`: SIGINT (Ctrl-C) and SIGTERM set :attr:`StopSignals.reason`; the
  stream loop ends after the frame in hand, and the outputs and the summary are written.
  A second signal interrupts at once (KeyboardInterrupt).
- :class:`StreamFiles`: ``frames.jsonl``, ``trajectory_kitti.txt``, ``trajectory_tum.txt``
  appended frame by frame (:mod:`savo.infer.stream.records`), ``trajectory_refined_kitti.txt``
  (the keyframe-refined trajectory, :mod:`savo.infer.engine.refinement`) appended as each
  keyframe stretch closes (at most two frames behind; whole lines, so a kill keeps what was
  written), and ``stream.json``, the settings of the run that ``--resume`` checks. A
  resumed run keeps the refined file's lines up to the frames done and fills the ones it
  lacks (the open stretch of the stopped run) with the online poses: the refined
  trajectory goes on from the online pose there. At the end, :func:`write_refined_tum`
  gives it a TUM file with the frames' timestamps (``trajectory_refined_tum.txt``).
- :func:`resume_point`: what a stopped run left (frames done, the last pose, the source
  position to start from, skips so far), after cutting its files back to whole records.

Each frame is committed by its ``frames.jsonl`` line, written last (after the depth map
and the trajectory lines): a run killed between them is resumed from the last record, and
the trajectory files are rewritten from the records (they never hold a pose the records
lack).
"""

from __future__ import annotations

import itertools
import logging
import signal
import threading
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from savo.errors import ArgumentError, DataError, SavoError
from savo.infer.stream.records import TUM_HEADER, AppendLog, dumps, iter_records, kitti_line, tum_line
from savo.io.poses import read_kitti_poses, write_tum
from savo.utils.atomic import atomic_open, atomic_write_json

__all__ = ["StopSignals", "StreamFiles", "StreamState", "ResumePoint", "resume_point", "RECORDS", "RUN_INFO", "SPILL",
           "REFINED", "REFINED_TUM", "scale_kitti_file", "read_refined", "write_refined_tum"]

log = logging.getLogger(__name__)

RECORDS = "frames.jsonl"
RUN_INFO = "stream.json"
KITTI = "trajectory_kitti.txt"
TUM = "trajectory_tum.txt"
REFINED = "trajectory_refined_kitti.txt"
REFINED_TUM = "trajectory_refined_tum.txt"
#: Model-unit depth maps waiting for the ``--camera-height`` scale (kept for ``--resume``).
SPILL = "depth_spill.f32"
#: The settings a resumed run must share with the run it continues.
RESUME_KEYS = ("input", "checkpoint", "fps", "depth_scale", "camera_height", "calib", "fx", "fy", "cx", "cy", "pose",
               "fuse_depth", "refine", "fine_flow")


class StopSignals:
    """Context manager: SIGINT / SIGTERM set :attr:`reason` (``SIGINT`` | ``SIGTERM``) instead
    of killing the process; a second one raises KeyboardInterrupt. Outside the main thread
    (where Python cannot install handlers) it does nothing."""

    def __init__(self):
        self.reason: str | None = None
        self._previous: dict[int, Any] = {}

    def _handle(self, signum, frame) -> None:
        if self.reason is not None:
            raise KeyboardInterrupt
        self.reason = signal.Signals(signum).name
        log.warning("%s: stopping after the frame in hand (send it again to stop at once)", self.reason)

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}


@dataclass
class ResumePoint:
    """What a stopped run left in OUT (see :func:`resume_point`)."""

    frames: int  # frames done (the next output index)
    last_pose: np.ndarray  # (4, 4) model-unit pose of the last frame done
    source_index: int  # the input position of the last frame done (the one the engine re-primes on)
    native_hw: tuple[int, int]
    skipped: Counter = field(default_factory=Counter)
    records: int = 0  # lines of frames.jsonl kept
    depth_scale: float | None = None  # the depth stage's scale at the last frame done (None: none known)
    intrinsics_found: dict[str, Any] | None = None  # the estimate that replaced a prior during the run (stream.json)


def _check_settings(out: Path, info: dict[str, Any], saved: dict[str, Any]) -> None:
    """ArgumentError naming each setting that differs from the run being resumed."""
    # A key the stopped run's stream.json lacks (written before it was recorded) is not checked.
    diffs = [f"{k} {saved.get(k)!r} -> {info.get(k)!r}" for k in RESUME_KEYS if k in saved and saved[k] != info.get(k)]
    if diffs:
        raise ArgumentError(
            f"--resume: {out} holds a run with other settings ({'; '.join(diffs)}); "
            "resume with the same ones, or give another --out"
        )


def resume_point(out: Path, info: dict[str, Any]) -> ResumePoint | None:
    """Where the run in ``out`` stopped; None when it has no frame done (start afresh).

    ``info``: this run's settings (:meth:`StreamFiles.run_info`), checked against the
    stopped run's ``stream.json``. Skips after the last frame done are dropped (they are
    met again). One pass over the records: memory does not grow with their number."""
    import json

    last, lines, kept, frames = None, 0, 0, 0
    skipped: Counter = Counter()
    pending: Counter = Counter()  # skips after the last frame done so far
    for rec in iter_records(out / RECORDS):
        lines += 1
        if "frame" not in rec:
            pending[rec.get("skipped", "?")] += 1
            continue
        if rec["frame"] != frames:
            raise DataError(out / RECORDS, f"line {lines}: frame {rec['frame']} where {frames} was expected (edited by hand?)")
        frames += 1
        last, kept = rec, lines
        skipped.update(pending)
        pending.clear()
    if last is None:
        return None
    try:
        saved = json.loads((out / RUN_INFO).read_text())
    except (OSError, ValueError):
        raise DataError(out / RUN_INFO, "missing or damaged: the settings of the run to resume are unknown") from None
    _check_settings(out, info, saved)
    depth = last.get("depth") or {}
    return ResumePoint(
        depth_scale=float(depth["scale"]) if depth.get("scale_source") in ("frame", "last") else None,
        frames=frames,
        last_pose=pose_of(last),
        source_index=int(last["source_index"]),
        native_hw=tuple(saved["native_size"]),
        skipped=skipped,
        records=kept,
        intrinsics_found=saved.get("intrinsics_found"),
    )


def pose_of(record: dict[str, Any]) -> np.ndarray:
    """The (4, 4) model-unit pose of a frame record."""
    pose = np.eye(4)
    pose[:3, :] = np.asarray(record["pose"], dtype=np.float64).reshape(3, 4)
    return pose


def write_trajectories(out: Path, records: Iterable[dict[str, Any]], scale: float = 1.0) -> None:
    """Both trajectory files whole from the frame ``records`` (translations times
    ``scale``), atomically and one line at a time (a resumed run's start, the metric rewrite)."""
    with atomic_open(out / KITTI) as kitti, atomic_open(out / TUM) as tum:
        tum.write(TUM_HEADER + "\n")
        for rec in records:
            if "frame" not in rec:
                continue
            pose = pose_of(rec)
            pose[:3, 3] *= scale
            kitti.write(kitti_line(pose) + "\n")
            tum.write(tum_line(rec["t"], pose) + "\n")


def _complete_lines(path: Path) -> int:
    """Complete (newline-ended) lines at the start of ``path`` (0 where it does not exist)."""
    if not path.is_file():
        return 0
    n = 0
    with open(path, "rb") as f:
        for raw in f:
            if not raw.endswith(b"\n"):
                break
            n += 1
    return n


def scale_kitti_file(path: Path, scale: float) -> None:
    """A KITTI trajectory file rewritten atomically with its translations times ``scale``."""
    if not path.is_file():
        return
    lines = path.read_text().splitlines()
    with atomic_open(path) as f:
        for line in lines:
            v = np.array([float(x) for x in line.split()])
            if len(v) != 12:
                continue
            v[[3, 7, 11]] *= scale
            pose = np.eye(4)
            pose[:3, :] = v.reshape(3, 4)
            f.write(kitti_line(pose) + "\n")


def read_refined(out: Path) -> np.ndarray | None:
    """(N, 4, 4) poses of ``trajectory_refined_kitti.txt`` in ``out``, None where it is missing
    or empty."""
    src = out / REFINED
    if not src.is_file() or src.stat().st_size == 0:
        return None
    return read_kitti_poses(src)


def write_refined_tum(out: Path, poses: np.ndarray, times: np.ndarray) -> bool:
    """``trajectory_refined_tum.txt``: the refined trajectory (``poses``, :func:`read_refined`
    of the final file: after any metric rewrite) with each frame's timestamp (``times``, the
    records' ``t`` in order), written whole and atomically at the end of a run; False (and
    nothing written) where its poses do not pair one to one with the records."""
    if len(poses) != len(times):
        log.warning("%s has %d poses for %d frames: %s not written", out / REFINED, len(poses), len(times), REFINED_TUM)
        return False
    write_tum(out / REFINED_TUM, poses, times)
    return True


class StreamFiles:
    """The per-frame files of a run in ``out``, appended as frames finish.

    ``resume``: continue a stopped run (its records kept, the trajectories rewritten from
    them); None: start empty.
    """

    def __init__(self, out: Path, resume: ResumePoint | None = None, fsync_every: int = 100):
        self.out = out
        keep = None
        if resume is not None:
            keep = resume.records
            write_trajectories(out, itertools.islice(iter_records(out / RECORDS), keep))
        self.records = AppendLog(out / RECORDS, keep_lines=keep, fsync_every=fsync_every)
        n = None if resume is None else resume.frames
        self.kitti = AppendLog(out / KITTI, keep_lines=n, fsync_every=fsync_every)
        self.tum = AppendLog(out / TUM, keep_lines=n, header=TUM_HEADER, fsync_every=fsync_every)
        m = 0 if n is None else min(_complete_lines(out / REFINED), n)
        self.refined = AppendLog(out / REFINED, keep_lines=m or None, fsync_every=fsync_every)
        if n is not None and m < n:  # the stopped run's open stretch: its online poses
            done = (rec for rec in iter_records(out / RECORDS) if "frame" in rec)
            for rec in itertools.islice(done, m, n):
                self.refined.write(kitti_line(pose_of(rec)))

    @staticmethod
    def run_info(opts, source, native_hw, checkpoint) -> dict[str, Any]:
        """The settings of a run (``stream.json``; those of :data:`RESUME_KEYS` must match on resume)."""
        return {
            "input": str(opts.input),
            "input_kind": source.kind,
            "checkpoint": None if checkpoint is None else str(checkpoint),
            "fps": source.fps,
            "depth_scale": opts.depth_scale,
            "camera_height": opts.camera_height,
            "calib": None if opts.calib is None else str(opts.calib),
            "fx": opts.fx, "fy": opts.fy, "cx": opts.cx, "cy": opts.cy,
            "native_size": None if native_hw is None else list(native_hw),
            "pose": opts.pose,
            "fuse_depth": opts.fuse_depth,
            "refine": opts.refine,
            "fine_flow": opts.fine_flow,
        }

    def write_info(self, info: dict[str, Any]) -> None:
        atomic_write_json(self.out / RUN_INFO, info)

    def frame(self, pose: np.ndarray, record: dict[str, Any]) -> None:
        """Append one frame done: its trajectory lines, then its record (the commit)."""
        self.kitti.write(kitti_line(pose))
        self.tum.write(tum_line(record["t"], pose))
        self.records.write(dumps(record))

    def skip(self, record: dict[str, Any]) -> None:
        self.records.write(dumps(record))

    def refined_pose(self, pose: np.ndarray) -> None:
        """Append the refined trajectory's next line."""
        self.refined.write(kitti_line(pose))

    def close(self) -> None:
        for f in (self.kitti, self.tum, self.refined, self.records):
            f.close()


@dataclass
class StreamState:
    """What :func:`_run_stream` did: frames done (this run and before a resume), why it
    stopped, skips, the ground fit, timings."""

    frames: int = 0  # frames done in OUT (including those of the run resumed)
    new_frames: int = 0  # frames done by this run
    native_hw: tuple[int, int] | None = None
    skipped: Counter = field(default_factory=Counter)
    stopped: str | None = None  # SIGINT | SIGTERM | max_seconds | max_frames | error
    resumed_from: int | None = None
    ground_fit: dict[str, Any] | None = None
    metric: float | None = None  # the metric scale applied to the depth maps (None: model units)
    depth_fused: bool = False  # the maps are the engine's fused ones, each in the trajectory's units
    depth_rescaled: int = 0  # frames written before the first scale was known, written again with it
    trajectory_scale: float = 1.0  # applied to the recorded trajectory (the geometric pose's road steps are metres already)
    error: SavoError | None = None
    wall_s: float = 0.0  # seconds of the stream loop (and of the rescaled depth writes)
    intrinsics: dict[str, Any] | None = None  # summary.json's intrinsics (given / estimated / prior), None: none
