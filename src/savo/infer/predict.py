"""Running a checkpoint over data: ``savo infer`` folders, Eigen-split depth, whole sequences.

- :func:`infer_to_folder`: the ``savo infer`` pipeline (a video or an image folder in,
  depth maps, trajectories, a plot and ``summary.json`` out; see :mod:`savo.infer.writers`).
- :func:`predict_split_depths`: disparities of the Eigen test images for ``savo eval-depth``.
- :func:`predict_sequence`: depth of every frame and the trajectory of one sequence.

**Context of an Eigen test image.** The network was trained on clips of ``seq_len``
frames (``cfg.data.seq_len``, 15 in the paper) whose LSTM starts from zeros and whose first
flow comes from the frame before the clip. Each test image is therefore predicted as the
*last frame of such a clip*: the ``seq_len - 1`` frames before it (``frame_step`` apart,
as in training) run through the flow encoder and the CodeLSTM, the first one with the flow
from its own predecessor, and the test image's disparity is read at the end. Near the
start of a drive (or where earlier frames are missing on disk) the clip is as long as the
consecutive frames present allow, down to the test image alone (zero flow). Only the flow
encoder, the LSTM and DepthNet run for this (no pose net). Each test image gets its own
fresh clip, so the result does not depend on the order or the set of test images.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from array import array
from collections import Counter, OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Sequence

import numpy as np

from savo import weights
from savo.errors import ArgumentError, DataError, SavoError
from savo.eval.velodyne import read_eigen_test_files, split_file
from savo.infer import writers
from savo.infer.frame_screen import FrameScreen
from savo.infer.ground_scale import DepthSpill, GroundScale
from savo.infer.stream_log import frame_record, iter_records, skip_record
from savo.infer.stream_run import RECORDS, SPILL, StopSignals, StreamFiles, resume_point, write_trajectories
from savo.io.kitti import read_image

# The modules that load torch or OpenCV (the engine, video sources, datasets, flow) are
# imported where they are used: importing this module stays cheap.
if TYPE_CHECKING:  # annotations only
    from savo.infer.odometry import Precision

log = logging.getLogger(__name__)

__all__ = [
    "InferOptions",
    "infer_to_folder",
    "predict_split_depths",
    "predict_sequence",
    "clip_disparity",
    "context_clip",
    "resolve_intrinsics",
]

log = logging.getLogger(__name__)


def _engine(checkpoint, device, **kwargs):
    from savo.infer.odometry import Odometry

    if isinstance(checkpoint, Odometry):
        return checkpoint
    if checkpoint is None:
        raise SavoError("no checkpoint given")
    return Odometry.from_checkpoint(checkpoint, device=device, **kwargs)


def _progress(iterable: Iterable | None, total: int | None, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="frame", disable=not enabled, file=sys.stderr, dynamic_ncols=True)


# ---------------------------------------------------------------------------- intrinsics
def resolve_intrinsics(
    calib: str | Path | None,
    fx: float | None,
    fy: float | None,
    cx: float | None,
    cy: float | None,
    image_hw: tuple[int, int],
    check: bool = True,
) -> np.ndarray | None:
    """K (3, 3) of the input frames (native size ``image_hw``) from a calib file or fx/fy/cx/cy.

    ``calib``: a KITTI calib file (P2 / P_rect_02, else P0 / P_rect_00) or 9 / 12 numbers
    (:func:`savo.data.folder.read_intrinsics_file`). ``fy`` defaults to ``fx``, ``cx`` / ``cy``
    to the image centre ``(w-1)/2``, ``(h-1)/2``. Neither: None (inference runs without K).
    With ``check``, K must fit frames of ``image_hw`` (:func:`fit_intrinsics`: a calib file
    that states another image size of the same shape is rescaled with a warning).
    """
    manual = [v is not None for v in (fx, fy, cx, cy)]
    if calib is not None and any(manual):
        raise SavoError("give either --calib FILE or --fx/--fy/--cx/--cy, not both")
    if calib is not None:
        from savo.data.folder import read_intrinsics_file

        K = read_intrinsics_file(calib)
        return fit_intrinsics(K, image_hw, calib, calib_image_size(calib)) if check else K
    if not any(manual):
        return None
    if fx is None:
        raise SavoError("--fy/--cx/--cy need --fx too")
    h, w = image_hw
    fy = fx if fy is None else fy
    cx = (w - 1) / 2.0 if cx is None else cx
    cy = (h - 1) / 2.0 if cy is None else cy
    values = (fx, fy, cx, cy)
    if not all(math.isfinite(v) for v in values) or fx <= 0 or fy <= 0:
        raise SavoError(f"intrinsics must be finite with fx, fy > 0, got fx={fx} fy={fy} cx={cx} cy={cy}")
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return fit_intrinsics(K, image_hw, "--fx/--fy/--cx/--cy") if check else K


def calib_image_size(path: str | Path) -> tuple[int, int] | None:
    """(width, height) a KITTI raw calib file states for its rectified images (``S_rect_02``,
    else ``S_rect_00``), None when it states none (odometry calib files, plain K files)."""
    from savo.io.kitti import read_calib_file

    try:
        calib = read_calib_file(path)
    except DataError:
        return None  # a plain file of 9 / 12 numbers
    for key in ("S_rect_02", "S_rect_00"):
        if key in calib and calib[key].size == 2:
            return int(round(calib[key][0])), int(round(calib[key][1]))
    return None


def fit_intrinsics(K: np.ndarray, image_hw: tuple[int, int], where, stated_wh: tuple[int, int] | None = None) -> np.ndarray:
    """K checked against frames of ``image_hw`` (h, w); DataError naming ``where`` otherwise.

    - the calib file states another image size (``stated_wh``) of the same aspect ratio
      (within 1 %): K is scaled to the frames, with a warning (a calibration of the full-size
      camera for downscaled frames); another aspect ratio (a crop?): an error;
    - the principal point outside the frames: an error (a calibration for another image size);
    - a focal length that is zero, negative or not finite: an error.
    """
    K = np.asarray(K, dtype=np.float64).copy()
    h, w = image_hw
    if not (np.isfinite(K).all() and K[0, 0] > 0 and K[1, 1] > 0):
        raise DataError(where, f"the focal lengths must be positive, got fx={K[0, 0]:g} fy={K[1, 1]:g}")
    if stated_wh is not None and tuple(stated_wh) != (w, h):
        sw, sh = stated_wh
        if abs((w / sw) / (h / sh) - 1.0) > 0.01:
            raise DataError(
                where, f"is the calibration of {sw}x{sh} images, the frames are {w}x{h} (another aspect ratio: "
                "cropped?); give the calibration of these frames"
            )
        K[0] *= w / sw
        K[1] *= h / sh
        log.warning("%s: the calibration is for %dx%d images, the frames are %dx%d: K scaled by %.4g", where, sw, sh, w, h, w / sw)
    cx, cy = K[0, 2], K[1, 2]
    if not (0.0 <= cx <= w - 1 and 0.0 <= cy <= h - 1):
        raise DataError(
            where,
            f"the principal point ({cx:.1f}, {cy:.1f}) lies outside the {w}x{h} frames: a calibration for another "
            f"image size (about {2 * cx + 1:.0f}x{2 * cy + 1:.0f} if centred)? give the calibration of these frames",
        )
    return K


# ---------------------------------------------------------------------------- savo infer
@dataclass
class InferOptions:
    """Arguments of :func:`infer_to_folder` (the ``savo infer`` flags).

    ``checkpoint`` None: the shipped default weights (:func:`savo.weights.default_checkpoint`).
    ``pose``: ``geometric`` (default: essential matrix of the dense flow, length from the
    learned depth; :mod:`savo.infer.geometric_pose`) or ``network`` (PoseMaskNet).
    ``camera_height`` (metres): depth and trajectory in metres. With the geometric pose each
    step's length comes from the height of the road the two views triangulate; with the
    network's, from the ground plane fitted in the predicted depth
    (:mod:`savo.infer.ground_scale`). Needs the intrinsics, excludes ``depth_scale``.
    """

    checkpoint: str | Path | None
    input: str | Path
    out: str | Path
    calib: str | Path | None = None
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    save_npy: bool = False
    colormap: bool = True
    plot: bool = True
    max_frames: int | None = None
    device: str = "cpu"
    fps: float | None = None
    depth_scale: float = 1.0
    lstm_window: int | None = None
    progress: bool = True
    camera_height: float | None = None
    precision: Precision = "auto"  # auto | fp32 | bf16 (savo.infer.odometry.choose_precision)
    pose: str = "geometric"  # geometric | network (savo.infer.geometric_pose.POSE_MODES)
    resume: bool = False  # continue the run stopped in ``out`` (savo.infer.stream_run)
    max_seconds: float | None = None  # stop after this many seconds of the stream (a live source)
    read_timeout: float = 10.0  # seconds a live source may go without a frame before it counts as stalled
    skip_duplicates: bool = True  # skip blank frames and frames repeating the last one (savo.infer.frame_screen)


def check_device(spec: str, flag: str = "--device") -> None:
    """ArgumentError when ``spec`` names a device this machine lacks (CUDA without CUDA)."""
    from savo.train.distributed import resolve_device

    if isinstance(spec, str):
        try:
            resolve_device(spec)
        except SavoError as e:
            raise ArgumentError(f"{flag}: {e}") from None


def check_infer_arguments(opts: InferOptions) -> None:
    """ArgumentError naming the flag for out-of-range ``savo infer`` arguments (before any work)."""
    scale = opts.depth_scale
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise ArgumentError(f"--scale must be a positive number, got {scale}")
    if opts.lstm_window is not None and opts.lstm_window < 1:
        raise ArgumentError(
            f"--lstm-window must be at least 1 frame (or left out: carry the state over the stream), got {opts.lstm_window}"
        )
    if opts.max_frames is not None and opts.max_frames < 1:
        raise ArgumentError(f"--max-frames must be at least 1, got {opts.max_frames}")
    if opts.fps is not None and not (math.isfinite(opts.fps) and opts.fps > 0):
        raise ArgumentError(f"--fps must be a positive number, got {opts.fps}")
    if opts.max_seconds is not None and not (math.isfinite(opts.max_seconds) and opts.max_seconds > 0):
        raise ArgumentError(f"--max-seconds must be a positive number, got {opts.max_seconds}")
    if not (math.isfinite(opts.read_timeout) and opts.read_timeout > 0):
        raise ArgumentError(f"--read-timeout must be a positive number of seconds, got {opts.read_timeout}")
    check_camera_height(opts.camera_height, opts.calib, opts.fx, scale)
    check_pose_mode(opts.pose)
    check_device(opts.device)


def check_pose_mode(pose: str) -> None:
    """ArgumentError for a ``--pose`` that is not one of :data:`savo.infer.geometric_pose.POSE_MODES`."""
    from savo.infer.geometric_pose import POSE_MODES

    if pose not in POSE_MODES:
        raise ArgumentError(f"--pose must be one of {', '.join(POSE_MODES)}, got {pose!r}")


def check_camera_height(height: float | None, calib, fx, depth_scale: float = 1.0) -> None:
    """ArgumentError for a ``--camera-height`` that is not a positive number of metres, that
    comes without intrinsics (the ground is found by back-projecting the depth with K) or
    together with ``--scale``."""
    if height is None:
        return
    if not (isinstance(height, (int, float)) and math.isfinite(height) and height > 0):
        raise ArgumentError(f"--camera-height must be a positive number of metres, got {height}")
    if calib is None and fx is None:
        raise ArgumentError(
            "--camera-height needs the camera intrinsics (--calib FILE or --fx F [--cx X --cy Y]): "
            "the ground plane is found by back-projecting the predicted depth"
        )
    if depth_scale != 1.0:
        raise ArgumentError("give --scale or --camera-height, not both (--camera-height finds the scale itself)")


def infer_to_folder(opts: InferOptions) -> dict[str, Any]:
    """Run the online engine over a video / image folder / live source and write every output.

    The depth maps, the trajectories and the per-frame records are written as the frames
    finish (:mod:`savo.infer.stream_run`): a run stopped by Ctrl-C / SIGTERM, ``max_frames``
    or ``max_seconds`` writes its summary (``stopped`` says why) and a killed one leaves
    whole files for every frame done; ``opts.resume`` continues either. Returns the summary
    (also written to ``OUT/summary.json``). Raises SavoError for a missing or unreadable
    input or checkpoint, naming the file; an error in the middle of the stream (a frame of
    another size) is raised after the frames before it and the summary are written.
    """
    out = Path(opts.out)
    source = _open_input(opts, out)  # arguments, input, output folder and calib file first
    checkpoint, engine = _load_engine(opts)
    from savo.infer.odometry import give_geometry_a_core

    with StopSignals() as stop, give_geometry_a_core(opts.pose == "geometric" and engine.device.type == "cpu"):
        stream = _run_stream(opts, out, source, engine, checkpoint, stop)
        records = _read_records(out, stream.trajectory_scale)
        outputs = _write_outputs(opts, out, engine, stream, records)
        summary = _summary(opts, source, engine, checkpoint, stream, outputs, records)
        writers.write_summary(out / "summary.json", summary)
    if stream.error is not None:
        raise stream.error
    return summary


@dataclass
class _Stream:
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
    trajectory_scale: float = 1.0  # applied to the recorded trajectory (the geometric pose's road steps are metres already)
    error: SavoError | None = None
    wall_s: float = 0.0  # seconds of the stream loop (and of the rescaled depth writes)


def _open_input(opts: InferOptions, out: Path):
    """Check the arguments, open the input (a video, image or live source), check the output
    path and read the calib file, so that a user error fails before the model loads."""
    from savo.infer.video_source import open_source

    check_infer_arguments(opts)
    source = open_source(opts.input, max_frames=opts.max_frames, fps=opts.fps, read_timeout=opts.read_timeout)
    if out.exists() and not out.is_dir():
        raise DataError(out, "output path exists and is not a folder")
    if opts.calib is not None:  # a bad calib file fails before the model loads
        resolve_intrinsics(opts.calib, opts.fx, opts.fy, opts.cx, opts.cy, (1, 1), check=False)
    return source


def _load_engine(opts: InferOptions):
    """(the checkpoint used: ``opts.checkpoint`` or the shipped default weights, the engine)."""
    checkpoint = opts.checkpoint
    if checkpoint is None:
        checkpoint = weights.default_checkpoint()
    engine = _engine(
        checkpoint, opts.device, depth_scale=opts.depth_scale, lstm_window=opts.lstm_window, precision=opts.precision,
        pose=opts.pose, camera_height=opts.camera_height if opts.pose == "geometric" else None,
        history=2,  # every frame goes to disk as it is done: the engine keeps only what the next step needs
    )
    return checkpoint, engine


class _Loop:
    """One pass over the source: each frame screened, through the engine, its depth map
    written (or spilled for the ground scale), its pose composed and appended."""

    def __init__(self, opts: InferOptions, out: Path, source, engine, checkpoint, stop: StopSignals):
        self.opts, self.out, self.source, self.engine, self.stop = opts, out, source, engine, stop
        self.checkpoint = checkpoint
        self.state = _Stream()
        self.screen = FrameScreen(skip_duplicates=opts.skip_duplicates, skip_blank=opts.skip_duplicates)
        self.ground = self.spill = self.files = None
        self.pose: np.ndarray | None = None  # model-unit pose of the last frame done
        self.offset = 0  # added to a live source's positions on resume (the timestamps go on)
        self.resume = None
        self.t_start = time.perf_counter()

    # ------------------------------------------------------------------ setup
    def start(self, first) -> None:
        """Open the outputs at the first frame (its size gives K), resuming when asked."""
        native_hw = first.image.shape[:2]
        K = resolve_intrinsics(self.opts.calib, self.opts.fx, self.opts.fy, self.opts.cx, self.opts.cy, native_hw)
        if K is not None:
            self.engine.set_intrinsics(K, native_hw)
        if self.resume is not None and tuple(self.resume.native_hw) != tuple(native_hw):
            raise ArgumentError(
                f"--resume: the input's frames are {native_hw[1]}x{native_hw[0]}, the run in {self.out} had "
                f"{self.resume.native_hw[1]}x{self.resume.native_hw[0]}"
            )
        self.state.native_hw = native_hw
        self.files = StreamFiles(self.out, self.resume)
        self.files.write_info(StreamFiles.run_info(self.opts, self.source, native_hw, self.checkpoint))
        if self.opts.camera_height is not None:
            self._open_ground_scale()
            if self.opts.colormap:
                writers.load_colormap()  # drawn at the end only: its import belongs to the start

    def _open_ground_scale(self) -> None:
        """The depth spill and, with the network's pose, the ground fit (on resume the spilled
        depth maps are fitted again); the geometric pose's steps come in metres from the road."""
        self.ground = None if self.engine.camera_height is not None else GroundScale(self.opts.camera_height)
        keep = 0 if self.resume is None else self.resume.frames
        shape = (self.engine.height, self.engine.width)
        if keep and not (self.out / SPILL).is_file():
            raise DataError(
                self.out / SPILL, "missing: the model-unit depth maps of the run to resume (--camera-height) are gone; "
                "start afresh with another --out"
            )
        self.spill = DepthSpill(self.out, name=SPILL, keep=keep, shape=shape)
        K = self.engine.intrinsics
        for depth in self.spill.frames() if self.ground is not None else ():
            self.ground.add(depth, K)

    def begin_resume(self) -> None:
        """Read the stopped run in OUT: frames done, last pose, skips (None: start afresh)."""
        info = StreamFiles.run_info(self.opts, self.source, None, self.checkpoint)
        self.resume = resume_point(self.out, info)
        if self.resume is None:
            log.warning("--resume: %s holds no frame done; starting from the first frame", self.out)
            return
        r = self.resume
        self.state.frames = self.state.resumed_from = r.frames
        self.state.skipped.update(r.skipped)
        self.pose = r.last_pose
        self.offset = r.source_index if self.source.live else 0

    # ------------------------------------------------------------------ per frame
    def skip(self, source_index: int, name: str, reason: str, detail: str) -> None:
        """Count and record an input frame skipped; warn for each unreadable file and the
        first few of a kind (every one is in frames.jsonl)."""
        self.state.skipped[reason] += 1
        n = self.state.skipped[reason]
        if n <= 3 or reason == "unreadable":
            where = self.source.path / name if self.source.kind == "folder" else name
            more = f" (further {reason} frames are counted in summary.json, listed in {RECORDS})" if n == 3 and reason != "unreadable" else ""
            log.warning("%s: %s%s", where, detail, more)
        if self.files is not None:
            self.files.skip(skip_record(source_index, name, reason, detail))

    def prime(self, frame) -> None:
        """The last frame of the resumed run through the engine (not written): the next
        frame's step starts from it."""
        self.engine.process(frame.image)
        self.screen.prime(frame.image)

    def frame(self, frame, read_ms: float) -> None:
        src = frame.source_index + self.offset
        why = self.screen.check(frame.image)
        if why is not None:
            self.skip(src, frame.name, *why)
            return
        result = self.engine.process(frame.image)
        t2 = time.perf_counter()
        index = self.state.frames
        if self.spill is None:
            writers.write_depth_frame(self.out, index, result.depth, save_npy=self.opts.save_npy, colormap=self.opts.colormap)
        else:
            if self.ground is not None:
                self.ground.add(result.depth, self.engine.intrinsics)
            self.spill.write(result.depth)
        ms = {k: v[-1] for k, v in self.engine.timings.items() if v}
        ms.update(read=read_ms, write=1000.0 * (time.perf_counter() - t2))
        self.pose = np.eye(4) if self.pose is None or result.relative is None else self.pose @ result.relative
        record = frame_record(index, src, frame.name, result, self.pose, src / self.source.fps, ms)
        record["wall_s"] = round(time.perf_counter() - self.t_start, 4)
        self.files.frame(self.pose, record)
        self.state.frames += 1
        self.state.new_frames += 1

    # ------------------------------------------------------------------ the loop
    def run(self) -> _Stream:
        from savo.infer.video_source import Skip

        opts, state = self.opts, self.state
        if opts.resume:
            self.begin_resume()
        start = 0 if self.resume is None or self.source.live else self.resume.source_index
        t_start = self.t_start = time.perf_counter()
        frames = self.source.stream(start)
        bar = _progress(None, self.source.expected_frames, "infer", opts.progress)
        bar.update(start)
        primed = self.resume is None
        try:
            while True:
                if self._should_stop(t_start):
                    break
                t0 = time.perf_counter()
                item = next(frames, None)
                if item is None:
                    break
                if self.files is None and not isinstance(item, Skip):
                    self.start(item)
                if isinstance(item, Skip):  # before the first frame: counted, not recorded
                    self.skip(item.source_index + self.offset, item.name, item.reason, item.detail)
                elif not primed:
                    self.prime(item)
                    primed = True
                else:
                    self.frame(item, 1000.0 * (time.perf_counter() - t0))
                bar.update(1)
        except DataError as e:  # a frame of another size, a full disk: what was done stays
            if self.files is None:
                raise  # before the first frame (intrinsics that do not fit it): nothing to keep
            state.stopped, state.error = "error", e  # raised by infer_to_folder after the summary
        finally:
            bar.close()
        state.wall_s = time.perf_counter() - t_start
        self.finish()
        return state

    def _should_stop(self, t_start: float) -> bool:
        state, opts = self.state, self.opts
        if self.stop.reason is not None:
            state.stopped = self.stop.reason
        elif opts.max_seconds is not None and time.perf_counter() - t_start >= opts.max_seconds:
            state.stopped = "max_seconds"
        return state.stopped is not None

    def finish(self) -> None:
        """Close the per-frame files; with a ground fit, scale the depth maps and trajectories."""
        state = self.state
        if state.stopped is None and self.source.end == "max_frames":
            state.stopped = "max_frames"
        if self.files is not None:
            self.files.close()
        if self.spill is None:
            return
        t0 = time.perf_counter()
        if self.ground is not None:
            state.ground_fit = self.ground.result()
            state.metric = state.ground_fit["scale"]
            state.trajectory_scale = state.metric or 1.0
        else:
            state.ground_fit = _road_scale_summary(self.engine, self.opts.camera_height)
            state.metric = state.ground_fit["scale"]
        try:
            _apply_ground_scale(self.opts, self.out, self.spill, state.metric or 1.0, state.trajectory_scale)
        finally:
            # Kept while the input is not done, for --resume to fit and scale every frame.
            self.spill.close(remove=state.stopped is None)
        state.wall_s += time.perf_counter() - t0


def _run_stream(opts: InferOptions, out: Path, source, engine, checkpoint, stop: StopSignals) -> _Stream:
    """Every frame through the engine, its outputs appended as it finishes (:class:`_Loop`)."""
    state = _Loop(opts, out, source, engine, checkpoint, stop).run()
    if state.frames == 0 and state.error is None:
        raise DataError(opts.input, "no frame to process (every frame was skipped or the source sent none)")
    return state


def _road_scale_summary(engine, camera_height: float) -> dict[str, Any]:
    """The ``ground_plane`` record of a geometric-pose run: the metres per depth unit from the
    road the two views triangulate, and how many steps took their length from it."""
    lengths = engine.length_counts
    steps = sum(lengths.values())
    if engine.metric_factor is None:
        log.warning("--camera-height: no road found in any of the %d steps; depth and trajectory stay in model units", steps)
    return {
        "method": "road triangulated by the geometric pose (savo.infer.geometric_pose)",
        "camera_height_m": camera_height,
        "scale": engine.metric_factor,
        "frames": steps,
        "frames_fitted": lengths["road"],
        "step_lengths": dict(lengths),
    }


def _apply_ground_scale(opts: InferOptions, out: Path, spill, metric: float, trajectory_scale: float) -> None:
    """The depth maps of ``spill`` written scaled by ``metric``; the trajectory files rewritten
    from the records scaled by ``trajectory_scale`` (``frames.jsonl`` keeps what the engine gave)."""
    for i, depth in enumerate(spill.frames()):
        writers.write_depth_frame(out, i, depth * np.float32(metric), save_npy=opts.save_npy, colormap=opts.colormap)
    if trajectory_scale != 1.0:
        write_trajectories(out, iter_records(out / RECORDS), scale=trajectory_scale)


@dataclass
class _Records:
    """What the summary and the plot need of ``frames.jsonl``, read in one pass (compact
    arrays, not the records: the memory of a long run's end stays small)."""

    poses: np.ndarray  # (N, 4, 4) positions only (identity rotations), metres when scaled
    ms: dict[str, np.ndarray]  # each stage's ms of every frame done
    sources: list[str]  # the first SUMMARY_SOURCES sources
    frames: int


def _read_records(out: Path, metric: float | None) -> _Records:
    xyz: array = array("d")
    ms: dict[str, array] = {}
    sources: list[str] = []
    frames = 0
    for rec in iter_records(out / RECORDS):
        if "frame" not in rec:
            continue
        frames += 1
        pose = rec["pose"]
        xyz.extend((pose[3], pose[7], pose[11]))
        for k, v in rec["ms"].items():
            ms.setdefault(k, array("d")).append(v)
        if len(sources) < SUMMARY_SOURCES:
            sources.append(rec["source"])
    poses = np.tile(np.eye(4), (frames, 1, 1))
    poses[:, :3, 3] = np.frombuffer(xyz, dtype=np.float64).reshape(frames, 3) * (metric or 1.0)
    return _Records(poses, {k: np.frombuffer(v, dtype=np.float64) for k, v in ms.items()}, sources, frames)


def _write_outputs(opts: InferOptions, out: Path, engine, stream: _Stream, records: _Records) -> dict[str, str]:
    """calib.txt and the top-view plot (the trajectories are written already); the names
    of the outputs in OUT by kind."""
    outputs = {"depth": "depth/", "trajectory_kitti": "trajectory_kitti.txt", "trajectory_tum": "trajectory_tum.txt",
               "records": RECORDS}
    if opts.save_npy:
        outputs["depth_npy"] = "depth_npy/"
    if opts.colormap:
        outputs["depth_color"] = "depth_color/"
    if engine.intrinsics is not None:
        writers.write_calib(out / "calib.txt", engine.intrinsics)
        outputs["calib"] = "calib.txt"
    if opts.plot and records.frames:
        title = f"{Path(str(opts.input)).name}: {records.frames} frames"
        writers.plot_top_view(out / "trajectory_top.png", records.poses, title=title)
        outputs["trajectory_plot"] = "trajectory_top.png"
    if stream.stopped is not None and opts.camera_height is not None:
        outputs["depth_spill"] = SPILL
    return outputs


def _pose_summary(engine) -> dict[str, Any]:
    """Where the steps' poses came from: the mode asked for and a count per source."""
    return {
        "mode": engine.pose_mode,
        "geometric": engine.uses_geometry,
        "sources": dict(engine.source_counts),
        "step_lengths": dict(engine.length_counts),
    }


#: Source names listed in summary.json at most (every one is in frames.jsonl).
SUMMARY_SOURCES = 1000


def _record_medians(records: _Records) -> dict[str, float]:
    """Median ms of each stage over the frames done after the first (the warm-up)."""
    return {k: float(np.median(v[1:] if len(v) > 1 else v)) for k, v in sorted(records.ms.items())}


def _stream_summary(source, stream: _Stream, records: _Records) -> dict[str, Any]:
    """The entries of the summary about the stream: how it ended, what was skipped, resumes."""
    out = {
        "stopped": stream.stopped,
        "stopped_note": "null: the input ended; SIGINT / SIGTERM: stopped by a signal; max_frames / max_seconds: "
        "the limit given; error: the error below, after the frames before it",
        "input_end": source.end,
        "input_end_detail": source.end_detail,
        "skipped": {k: int(stream.skipped.get(k, 0)) for k in ("unreadable", "duplicate", "blank")},
        "frames_this_run": stream.new_frames,
        "resumed_from_frame": stream.resumed_from,
        "fps_from": source.fps_from,
        "sources": records.sources,
    }
    if records.frames > SUMMARY_SOURCES:
        out["sources_note"] = f"the first {SUMMARY_SOURCES} of {records.frames}; every frame's source is in {RECORDS}"
    if stream.error is not None:
        out["error"] = str(stream.error)
    return out


def _summary(
    opts: InferOptions, source, engine, checkpoint, stream: _Stream, outputs: dict[str, str], records: _Records
) -> dict[str, Any]:
    """The summary of the run (``OUT/summary.json``): input, sizes, timings, scale, model, outputs."""
    ground_fit, wall = stream.ground_fit, stream.wall_s
    stages = _record_medians(records)
    cfg = engine.cfg
    # A run folder keeps its resolved config beside checkpoints/.
    run_config = Path(checkpoint).resolve().parent.parent / "config.yaml"
    scaled = stream.metric is not None
    summary = {
        "frames": stream.frames,
        "input": str(opts.input),
        "input_kind": source.kind,
        "fps": source.fps,
        "native_size": None if stream.native_hw is None else list(stream.native_hw),
        "network_size": [engine.height, engine.width],
        "device": str(engine.device),
        "ms_per_frame": {k: round(v, 3) for k, v in stages.items()},
        "ms_per_frame_note": "medians over frames after the first; 'total' is the engine step (preprocess..scale), "
        "read/write are decoding the input and writing the outputs",
        "throughput_fps": round(stream.new_frames / wall, 3) if wall > 0 else None,
        "path_length": writers.path_length(records.poses),
        "units": "metres: scaled so that the fitted ground plane is camera_height below the camera (ground_plane)"
        if scaled
        else "monocular: depth and translation share one unknown scale (model units x depth_scale)",
        "units_of_records": f"{RECORDS} poses: model units x depth_scale of the engine ({engine.depth_scale:g}), "
        "before any ground-plane scale",
        "depth_scale": engine.depth_scale * stream.metric if scaled else engine.depth_scale,
        "lstm_window": engine.lstm_window,
        "pose": _pose_summary(engine),
        "precision": engine.precision,
        "precision_reason": engine.precision_reason,
        "intrinsics_network": None if engine.intrinsics is None else engine.intrinsics.tolist(),
        "checkpoint": str(checkpoint),
        "config": str(run_config) if run_config.is_file() else None,
        "model": {
            k: getattr(cfg.model, k)
            for k in ("use_code", "use_lstm", "use_gan", "use_tc", "use_mask", "pose_uses_code", "pose_uses_flow",
                      "encoder_channels")
        },
        "train_seq_len": cfg.data.seq_len,
        "outputs": outputs,
        **_stream_summary(source, stream, records),
    }
    if ground_fit is not None:
        summary["ground_plane"] = ground_fit
    return summary


# ---------------------------------------------------------------------------- depth of clips
class _FrameCache:
    """Network-size frames, greys and flows of recently used files (test clips overlap)."""

    def __init__(self, engine, capacity: int = 64):
        from savo.data.flow import to_grey

        self.engine = engine
        self.to_grey = to_grey
        self.capacity = capacity
        self.frames: OrderedDict[Any, tuple[np.ndarray, np.ndarray | None]] = OrderedDict()
        self.flows: OrderedDict[Any, Any] = OrderedDict()

    def _put(self, store: OrderedDict, key, value) -> None:
        store[key] = value
        store.move_to_end(key)
        while len(store) > self.capacity:
            store.popitem(last=False)

    def frame(self, key, load: Callable[[], np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
        if key in self.frames:
            self.frames.move_to_end(key)
            return self.frames[key]
        small = self.engine.prepare(load())
        value = (small, self.to_grey(small) if self.engine.uses_flow else None)
        self._put(self.frames, key, value)
        return value

    def flow(self, key_a, key_b, grey_a, grey_b):
        key = (key_a, key_b)
        if key not in self.flows:
            self._put(self.flows, key, self.engine.flow_tensor(grey_a, grey_b))
        return self.flows[key]


def clip_disparity(
    engine,
    frames: Sequence[Any],
    has_predecessor: bool,
    cache: _FrameCache | None = None,
    *,
    return_code: bool = False,
):
    """(h, w) float32 disparity of the last frame of a clip, LSTM from zeros.

    ``frames``: the clip's images in order (arrays, or paths read with
    :func:`savo.io.kitti.read_image`); with ``has_predecessor`` the first entry is the frame
    before the clip and only serves the first flow, as in training. With ``return_code``:
    ``(disparity, refined code (D,) or None)``.
    """
    import torch

    if not frames:
        raise ValueError("clip_disparity: a clip needs at least one frame")
    cache = cache or _FrameCache(engine)
    model = engine.model
    # Only what reaches the last frame runs: with an LSTM, every frame's code (DepthNet only
    # for the last one); without an LSTM, the last frame and the flow from its predecessor.
    first = 1 if has_predecessor else 0
    if model.code_lstm is None:
        first = max(first, len(frames) - 1)
    needed = range(max(first - 1, 0), len(frames))
    # Files are cached by path (clips of nearby test images overlap); arrays are not cached.
    keys = {j: str(frames[j]) if isinstance(frames[j], (str, Path)) else None for j in needed}
    loaded = {}
    for j in needed:
        item = frames[j]
        if keys[j] is not None:
            loaded[j] = cache.frame(keys[j], lambda item=item: read_image(item))
        else:
            small = engine.prepare(item)
            loaded[j] = (small, cache.to_grey(small) if engine.uses_flow else None)

    def flow_into(j: int):
        if not engine.uses_flow or j == 0:
            return None  # the first frame of a stream: zero flow
        if keys[j - 1] is not None and keys[j] is not None:
            return cache.flow(keys[j - 1], keys[j], loaded[j - 1][1], loaded[j][1])
        return engine.flow_tensor(loaded[j - 1][1], loaded[j][1])

    lstm_state = None
    last = len(frames) - 1
    with torch.inference_mode():
        for j in range(first, last):  # context frames: flow code and LSTM step only
            flow = flow_into(j)
            if flow is None:
                flow = torch.zeros((1, 2, engine.height, engine.width), device=engine.device)
            code = model.flow_encoder(flow)
            _, lstm_state = model.code_lstm.step(code, lstm_state)
        disps, _, code, _ = model.encode_frame(engine.image_tensor(loaded[last][0]), flow_into(last), lstm_state)
        disp = disps[0][0, 0].float().cpu().numpy()
    if return_code:
        return disp, None if code is None else code[0].float().cpu().numpy()
    return disp


def context_clip(image_path: str | Path, length: int, frame_step: int = 1) -> tuple[list[Path], bool]:
    """The clip that predicts a test image: ``(paths, has_predecessor)``.

    ``image_path`` is a KITTI-style ``.../%010d.png``; the clip holds up to ``length - 1``
    consecutive earlier frames (``frame_step`` apart) that exist on disk and the image, and,
    when that full clip exists, the frame before it first (``has_predecessor``).
    """
    target = Path(image_path)
    frame = int(target.stem)
    chain = [target]
    for k in range(1, length + 1):  # length-1 context frames, then the predecessor
        earlier = frame - k * frame_step
        p = target.with_name(f"{earlier:0{len(target.stem)}d}{target.suffix}")
        if earlier < 0 or not p.is_file():
            break
        chain.append(p)
    chain.reverse()
    return chain, len(chain) == length + 1


def predict_split_depths(
    checkpoint: str | Path | Any,
    data_root: str | Path,
    split: str = "eigen",
    *,
    device: str = "cpu",
    context: int | None = None,
    progress: bool = True,
) -> np.ndarray:
    """Disparities (N, h, w) float32 at the network size of the ``split`` test images of KITTI raw.

    ``split``: a split name (``eigen``) or the path of a test-file list in either community
    layout. The order is that of the split file (as :func:`savo.eval.velodyne.export_gt_depths`).
    Each image is the last frame of a clip of ``context + 1`` frames (default:
    ``cfg.data.seq_len``; see the module docstring). ``checkpoint``: a path or an
    :class:`~savo.infer.odometry.Odometry`. Raises DataError listing missing test images.
    The values are disparities ``1 / depth`` in the model's (unknown-scale) units: evaluate
    them with median scaling.
    """
    root = Path(data_root)
    if not root.is_dir():
        raise DataError(root, "KITTI raw folder not found")
    split_path = Path(split)
    tests = read_eigen_test_files(split_path if split_path.suffix == ".txt" and split_path.is_file() else split_file(split))
    missing = [t.image_path(root) for t in tests if not t.image_path(root).is_file()]
    if missing:
        shown = ", ".join(str(p) for p in missing[:10])
        raise DataError(root, f"{len(missing)} of {len(tests)} test images are missing: {shown}" + (" ..." if len(missing) > 10 else ""))
    engine = _engine(checkpoint, device)
    length = int(engine.cfg.data.seq_len) if context is None else int(context) + 1
    if length < 1:
        raise SavoError(f"context must be at least 0, got {context}")
    step = max(1, int(engine.cfg.data.frame_step))
    cache = _FrameCache(engine, capacity=4 * length + 8)
    out = []
    for t in _progress(tests, len(tests), "eval-depth", progress):
        chain, has_prev = context_clip(t.image_path(root), length, step)
        out.append(clip_disparity(engine, chain, has_prev, cache))
    return np.stack(out).astype(np.float32)


def predict_sequence(
    checkpoint: str | Path | Any,
    images: str | Path | Iterable[Any],
    *,
    device: str = "cpu",
    depth_scale: float = 1.0,
    lstm_window: int | None = None,
    progress: bool = False,
    precision: Precision = "auto",
) -> tuple[np.ndarray, np.ndarray]:
    """Run the online engine over one whole sequence from its first frame.

    Args:
        checkpoint: a checkpoint path or an :class:`~savo.infer.odometry.Odometry` (reset here;
            it keeps its own ``depth_scale`` and ``lstm_window``, the arguments below apply
            to a checkpoint path).
        images: a folder or video path, or an iterable of images (arrays / tensors as
            :meth:`Odometry.step` accepts, or image file paths).
        lstm_window, precision: see :class:`~savo.infer.odometry.Odometry`.
    Returns:
        ``disps`` (N, h, w) float32 network disparities (``1 / depth``, no depth_scale) and
        ``trajectory`` (N, 4, 4) float64 camera-to-world poses (pose[0] = identity,
        translations times ``depth_scale``).
    """
    engine = _engine(checkpoint, device, depth_scale=depth_scale, lstm_window=lstm_window, precision=precision)
    engine.reset()
    if isinstance(images, (str, Path)):
        from savo.infer.video_source import open_source

        source = open_source(images)
        items: Iterable[Any] = (f.image for f in source)
        total = source.expected_frames
    else:
        items = images
        total = len(images) if hasattr(images, "__len__") else None
    disps = []
    for item in _progress(items, total, "predict", progress):
        if isinstance(item, (str, Path)):
            item = read_image(item)
        disps.append(engine.process(item).disp)
    if not disps:
        if isinstance(images, (str, Path)):
            raise DataError(images, "no frames to predict")
        raise ArgumentError("no frames to predict: images is empty")
    return np.stack(disps).astype(np.float32), engine.trajectory
