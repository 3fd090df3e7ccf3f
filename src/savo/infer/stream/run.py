"""The ``savo infer`` run: a video, an image folder or a live source in, depth maps,
trajectories, per-frame records and ``summary.json`` out (:func:`infer_to_folder`).

Each frame goes through the engine (:class:`savo.infer.engine.odometry.Odometry`) and its
outputs are appended as it finishes (:mod:`savo.infer.stream.run_files`): a run stopped by
Ctrl-C / SIGTERM, ``max_frames`` or ``max_seconds`` writes its summary, a killed one leaves
whole files for every frame done, and ``--resume`` continues either.
"""

from __future__ import annotations

import logging
import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, Callable

import numpy as np

from savo import weights
from savo.errors import ArgumentError, DataError, SavoError
from savo.infer.progress import progress_bar
from savo.infer.stream import writers
from savo.infer.stream.frame_screen import FrameScreen
from savo.infer.stream.ground_scale import DepthSpill, GroundScale
from savo.infer.stream.intrinsics import resolve_camera
from savo.infer.stream.options import InferOptions, check_infer_arguments
from savo.infer.stream.records import frame_record, iter_records, skip_record
from savo.infer.stream.run_files import (
    RECORDS,
    REFINED,
    SPILL,
    StopSignals,
    StreamFiles,
    StreamState,
    resume_point,
    scale_kitti_file,
    write_trajectories,
)
from savo.infer.stream.summary import engine_intrinsics, read_records, road_scale_summary, run_summary, write_outputs

__all__ = ["infer_to_folder", "load_engine", "MAX_PENDING"]

#: Depth maps kept (at the network size) to be written again once the first scale is known.
MAX_PENDING = 1000

log = logging.getLogger(__name__)


#: Frames the warm-up of the self-calibration reads at most (30 s of 10 Hz video).
SELF_CALIBRATION_FRAMES = 300


def load_engine(checkpoint, device, **kwargs):
    """The engine of a run: an :class:`~savo.infer.engine.odometry.Odometry` loaded from
    ``checkpoint`` (tests replace this function with a stand-in engine)."""
    from savo.infer.engine.odometry import Odometry

    if checkpoint is None:
        raise SavoError("no checkpoint given")
    return Odometry.from_checkpoint(checkpoint, device=device, **kwargs)


def infer_to_folder(opts: InferOptions) -> dict[str, Any]:
    """Run the online engine over a video / image folder / live source and write every output.

    The depth maps, the trajectories and the per-frame records are written as the frames
    finish (:mod:`savo.infer.stream.run_files`): a run stopped by Ctrl-C / SIGTERM, ``max_frames``
    or ``max_seconds`` writes its summary (``stopped`` says why) and a killed one leaves
    whole files for every frame done; ``opts.resume`` continues either. Returns the summary
    (also written to ``OUT/summary.json``). Raises SavoError for a missing or unreadable
    input or checkpoint, naming the file; an error in the middle of the stream (a frame of
    another size) is raised after the frames before it and the summary are written.
    """
    out = Path(opts.out)
    source = _open_input(opts, out)  # arguments, input, output folder and calib file first
    checkpoint, engine = _load_engine(opts)
    from savo.infer.engine.threads import give_geometry_a_core

    with StopSignals() as stop, give_geometry_a_core(opts.pose == "geometric" and engine.device.type == "cpu"):
        stream = _run_stream(opts, out, source, engine, checkpoint, stop)
        records = read_records(out, stream.trajectory_scale)
        outputs = write_outputs(opts, out, engine, stream, records)
        summary = run_summary(opts, source, engine, checkpoint, stream, outputs, records)
        writers.write_summary(out / "summary.json", summary)
    if stream.error is not None:
        raise stream.error
    return summary


def _open_input(opts: InferOptions, out: Path):
    """Check the arguments, open the input (a video, image or live source), check the output
    path and read the calib file, so that a user error fails before the model loads."""
    from savo.infer.stream.sources import open_source

    check_infer_arguments(opts)
    source = open_source(opts.input, max_frames=opts.max_frames, fps=opts.fps, read_timeout=opts.read_timeout)
    if out.exists() and not out.is_dir():
        raise DataError(out, "output path exists and is not a folder")
    if opts.calib is not None:  # a bad calib file fails before the model loads
        resolve_camera(opts.calib, opts.fx, opts.fy, opts.cx, opts.cy, (1, 1), check=False)
    return source


def _load_engine(opts: InferOptions):
    """(the checkpoint used: ``opts.checkpoint`` or the shipped default weights, the engine)."""
    from savo.infer.engine.odometry import fine_flow_settings  # lazy, as load_engine

    checkpoint = opts.checkpoint
    if checkpoint is None:
        checkpoint = weights.default_checkpoint()
    engine = load_engine(
        checkpoint, opts.device, depth_scale=opts.depth_scale, lstm_window=opts.lstm_window, precision=opts.precision,
        pose=opts.pose, camera_height=opts.camera_height if opts.pose == "geometric" else None, fuse_depth=opts.fuse_depth,
        refine=opts.refine, history=2,  # every frame goes to disk as it is done: the engine keeps only what the next step needs
        **(fine_flow_settings() if opts.fine_flow else {}),
    )
    return checkpoint, engine


class _Loop:
    """One pass over the source: each frame screened, through the engine, its depth map
    written (or spilled for the ground scale), its pose composed and appended."""

    def __init__(self, opts: InferOptions, out: Path, source, engine, checkpoint, stop: StopSignals):
        self.opts, self.out, self.source, self.engine, self.stop = opts, out, source, engine, stop
        self.checkpoint = checkpoint
        self.state = StreamState()
        self.screen = FrameScreen(skip_duplicates=opts.skip_duplicates, skip_blank=opts.skip_duplicates)
        self.ground = self.spill = self.files = None
        self.direct = False  # the engine fuses: its native-size maps are written as they come
        self.pending: list[tuple[int, np.ndarray]] = []  # (index, network-size learned depth) written before any scale
        self.pose: np.ndarray | None = None  # model-unit pose of the last frame done
        self.refined_pose: np.ndarray | None = None  # the refined trajectory's last line
        self.offset = 0  # added to a live source's positions on resume (the timestamps go on)
        self.resume = None
        self._found: dict | None = None  # the estimate that replaced the prior during the run (or the resumed run)
        self.t_start = time.perf_counter()
        # The depth maps of a frame are encoded and written on a thread of their own while the
        # engine runs the next frame (native-size PNGs cost tens of ms; the networks' core idles
        # while the geometry finishes); the frame is committed, its trajectory lines and record
        # appended, once they are on disk: a kill still never records a frame whose maps are not.
        self._writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="savo-write")
        self._in_flight: tuple[Future, Callable[[float], None]] | None = None

    # ------------------------------------------------------------------ setup
    def start(self, first) -> None:
        """Open the outputs at the first frame (its size gives K), resuming when asked."""
        from savo.infer.engine.self_calibration import intrinsics_record  # lazy: it loads OpenCV and torch

        native_hw = first.image.shape[:2]
        K, distortion = resolve_camera(self.opts.calib, self.opts.fx, self.opts.fy, self.opts.cx, self.opts.cy, native_hw)
        found = None if self.resume is None else self.resume.intrinsics_found
        if K is not None:
            self.state.intrinsics = intrinsics_record(K, "given", distortion=distortion, image_hw=native_hw)
        elif found is not None and self.opts.pose == "geometric":  # the stopped run's estimate replaced its prior
            self.state.intrinsics, self._found = dict(found), dict(found)
            K = np.array([[found["fx"], 0.0, found["cx"]], [0.0, found["fy"], found["cy"]], [0.0, 0.0, 1.0]])
            log.info("--resume: the intrinsics the stopped run found (fx = %.1f from frame %d) go on",
                     found["fx"], found["prior_until_frame"])
        elif self.opts.pose == "geometric" and not self.source.live:
            K = self._self_calibrate(native_hw)
        if K is not None:
            self.engine.set_intrinsics(K, native_hw, distortion, source=self.state.intrinsics["source"])
            if distortion is not None:
                log.info("%s: lens distortion %s (up to %.1f px at the edges): every frame is undistorted first",
                         self.opts.calib, " ".join(f"{v:g}" for v in distortion), self.state.intrinsics["distortion_edge_px"])
        if self.resume is not None and tuple(self.resume.native_hw) != tuple(native_hw):
            raise ArgumentError(
                f"--resume: the input's frames are {native_hw[1]}x{native_hw[0]}, the run in {self.out} had "
                f"{self.resume.native_hw[1]}x{self.resume.native_hw[0]}"
            )
        self.state.native_hw = native_hw
        self.direct = self.state.depth_fused = self.engine.uses_fusion
        self.files = StreamFiles(self.out, self.resume)
        self.files.write_info(self._run_info(native_hw))
        if self.opts.camera_height is not None and not self.direct:
            self._open_ground_scale()
            if self.opts.colormap:
                writers.load_colormap()  # drawn at the end only: its import belongs to the start

    def _self_calibrate(self, native_hw: tuple[int, int]) -> np.ndarray:
        """No intrinsics given: the warm-up over the input's first frames (read once more: a
        file or folder can be) estimates them, or keeps the stated prior where the motion
        does not show the focal length; every frame of the run then uses the answer. The
        warm-up's pair flows are the geometric stage's for the same frames: kept for it
        (:mod:`savo.infer.engine.known_flows`), they are not computed twice."""
        from savo.infer.engine.known_flows import KnownFlows  # lazy: the engine loads OpenCV and torch
        from savo.infer.engine.self_calibration import intrinsics_record
        from savo.infer.stream.calibration import calibrate_input, prior_metres_note

        limit = SELF_CALIBRATION_FRAMES if self.opts.max_frames is None else min(self.opts.max_frames, SELF_CALIBRATION_FRAMES)
        flows = KnownFlows() if self.resume is None else None  # a resumed run starts past the warm-up's frames
        cal = calibrate_input(self.opts.input, max_frames=limit, fps=self.opts.fps, read_timeout=self.opts.read_timeout,
                              geometry=self.engine.geometry_settings, known_flows=flows)
        self.engine.known_flows = flows
        est = cal.estimate
        if tuple(cal.native_hw) != tuple(native_hw):
            raise DataError(self.opts.input, f"the self-calibration read {cal.native_hw[1]}x{cal.native_hw[0]} frames, "
                            f"the run's are {native_hw[1]}x{native_hw[0]}")
        self.state.intrinsics = intrinsics_record(cal.K, est.source, cal)
        if est.observed:
            log.info("intrinsics estimated from the video (%d frames, %d windows): fx = fy = %.1f, cx = %.1f, cy = %.1f (+-%.1f %%)",
                     cal.frames, est.windows, cal.K[0, 0], cal.K[0, 2], cal.K[1, 2], 100 * est.sd_log_f)
        else:
            log.warning("no intrinsics given and %s: the prior fx = %.1f (0.7 x width) is used; give --calib or --fx "
                        "for a better trajectory%s", est.reason, cal.K[0, 0], prior_metres_note(self.opts.camera_height))
        return cal.K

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

    def _run_info(self, native_hw) -> dict:
        """stream.json: the run's settings, and the estimate that replaced the prior once found."""
        info = StreamFiles.run_info(self.opts, self.source, native_hw, self.checkpoint)
        if self._found is not None:
            info["intrinsics_found"] = self._found
        return info

    def _note_found_intrinsics(self, index: int) -> None:
        """The engine replaced the prior with its estimate after frame ``index``: summary.json's
        intrinsics and stream.json say so (a --resume goes on with it)."""
        rec = {**engine_intrinsics(self.engine), "prior_until_frame": index + 1}  # in the output's frames
        self.state.intrinsics, self._found = rec, rec
        self.files.write_info(self._run_info(self.state.native_hw))

    def begin_resume(self) -> None:
        """Read the stopped run in OUT: frames done, last pose, skips (None: start afresh)."""
        info = StreamFiles.run_info(self.opts, self.source, None, self.checkpoint)
        self.resume = resume_point(self.out, info)
        if self.resume is None:
            log.warning("--resume: %s holds no frame done; starting from the first frame", self.out)
            return
        r = self.resume
        self.engine.seed_depth_scale(r.depth_scale)  # the maps' scale goes on where the run stopped
        self.state.frames = self.state.resumed_from = r.frames
        self.state.skipped.update(r.skipped)
        self.pose = self.refined_pose = r.last_pose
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
            self.commit()  # the records stay in the order of the input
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
        self.commit()  # the previous frame, whose maps were written while this one ran
        index = self.state.frames
        if self.engine.prior_replaced_at is not None and self._found is None:
            self._note_found_intrinsics(index)
        self.pose = np.eye(4) if self.pose is None or result.relative is None else self.pose @ result.relative
        pose = self.pose
        ms = {k: v[-1] for k, v in self.engine.timings.items() if v}
        ms.update(read=read_ms)

        def write() -> float:
            t0 = time.perf_counter()
            if self.direct:
                self._write_direct(index, result)
            elif self.spill is None:
                writers.write_depth_frame(self.out, index, result.depth_native, save_npy=self.opts.save_npy,
                                          colormap=self.opts.colormap)
            else:
                if self.ground is not None:
                    self.ground.add(result.depth, self.engine.intrinsics)
                self.spill.write(result.depth)
            return 1000.0 * (time.perf_counter() - t0)

        def record(write_ms: float) -> None:
            rec = frame_record(index, src, frame.name, result, pose, src / self.source.fps, {**ms, "write": write_ms})
            rec["wall_s"] = round(time.perf_counter() - self.t_start, 4)
            self.files.frame(pose, rec)
            self._refined(result.refined)

        self._in_flight = (self._writer.submit(write), record)
        self.state.frames += 1
        self.state.new_frames += 1

    def _refined(self, steps) -> None:
        """Append the refined trajectory's lines of the steps the engine handed out."""
        for _, T in steps:
            self.refined_pose = T.copy() if self.refined_pose is None else self.refined_pose @ T
            self.files.refined_pose(self.refined_pose)

    def commit(self) -> None:
        """Wait for the frame in flight's maps and append its trajectory lines and record (a
        write error is raised here, and that frame stays uncommitted)."""
        if self._in_flight is None:
            return
        written, record = self._in_flight
        self._in_flight = None
        try:
            write_ms = written.result()
        except BaseException:
            self.state.frames -= 1
            self.state.new_frames -= 1
            raise
        record(write_ms)

    def _write_direct(self, index: int, result) -> None:
        """A fused map as it comes; a map with no scale yet (no frame with points so far) is
        kept at the network size and written again once a frame gives one."""
        writers.write_depth_frame(self.out, index, result.depth_native, save_npy=self.opts.save_npy, colormap=self.opts.colormap)
        if result.depth_scale_source == "none":
            if len(self.pending) < MAX_PENDING:
                self.pending.append((index, result.depth / np.float32(result.depth_factor)))
            return
        if self.pending and result.depth_scale_source == "frame":
            self._rewrite_pending(result.depth_factor)

    def _rewrite_pending(self, scale: float) -> None:
        from savo.geometry.depth_fusion import resize_depth

        for index, learned in self.pending:
            depth = resize_depth(learned * np.float32(scale), self.state.native_hw)
            writers.write_depth_frame(self.out, index, depth, save_npy=self.opts.save_npy, colormap=self.opts.colormap)
        self.state.depth_rescaled += len(self.pending)
        self.pending.clear()

    # ------------------------------------------------------------------ the loop
    def run(self) -> StreamState:
        from savo.infer.stream.sources import Skip

        opts, state = self.opts, self.state
        if opts.resume:
            self.begin_resume()
        start = 0 if self.resume is None or self.source.live else self.resume.source_index
        t_start = self.t_start = time.perf_counter()
        frames = self.source.stream(start)
        bar = progress_bar(None, self.source.expected_frames, "infer", opts.progress)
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
            self.commit()
        except DataError as e:  # a frame of another size, a full disk: what was done stays
            if self.files is None:
                raise  # before the first frame (intrinsics that do not fit it): nothing to keep
            state.stopped, state.error = "error", e  # raised by infer_to_folder after the summary
            try:
                self.commit()  # the frame before the error, whose maps may be written
            except DataError:
                pass  # its maps failed too: it stays uncommitted, as the error says
        finally:
            bar.close()
            self._writer.shutdown(wait=True)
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
            if state.error is None:
                self._refined(self.engine.flush_refinement())
            self.files.close()
        if self.pending:
            log.info("%d depth maps written before any frame gave a scale stay in the model's units x depth_scale",
                     len(self.pending))
            self.pending.clear()
        if self.direct and self.opts.camera_height is not None:
            state.ground_fit = road_scale_summary(self.engine, self.opts.camera_height)
            state.metric = state.ground_fit["scale"]  # the maps and the steps are metres already
            return
        if self.spill is None:
            return
        t0 = time.perf_counter()
        if self.ground is not None:
            state.ground_fit = self.ground.result()
            state.metric = state.ground_fit["scale"]
            state.trajectory_scale = state.metric or 1.0
        else:
            state.ground_fit = road_scale_summary(self.engine, self.opts.camera_height)
            state.metric = state.ground_fit["scale"]
        try:
            _apply_ground_scale(self.opts, self.out, self.spill, state.metric or 1.0, state.trajectory_scale, state.native_hw)
        finally:
            # Kept while the input is not done, for --resume to fit and scale every frame.
            self.spill.close(remove=state.stopped is None)
        state.wall_s += time.perf_counter() - t0


def _run_stream(opts: InferOptions, out: Path, source, engine, checkpoint, stop: StopSignals) -> StreamState:
    """Every frame through the engine, its outputs appended as it finishes (:class:`_Loop`)."""
    state = _Loop(opts, out, source, engine, checkpoint, stop).run()
    if state.frames == 0 and state.error is None:
        raise DataError(opts.input, "no frame to process (every frame was skipped or the source sent none)")
    return state



def _apply_ground_scale(opts: InferOptions, out: Path, spill, metric: float, trajectory_scale: float,
                        native_hw: tuple[int, int]) -> None:
    """The depth maps of ``spill`` written scaled by ``metric`` at the native size; the trajectory files rewritten
    from the records scaled by ``trajectory_scale`` (``frames.jsonl`` keeps what the engine gave)."""
    from savo.geometry.depth_fusion import resize_depth

    for i, depth in enumerate(spill.frames()):
        writers.write_depth_frame(out, i, resize_depth(depth * np.float32(metric), native_hw), save_npy=opts.save_npy,
                                  colormap=opts.colormap)
    if trajectory_scale != 1.0:
        write_trajectories(out, iter_records(out / RECORDS), scale=trajectory_scale)
        scale_kitti_file(out / REFINED, trajectory_scale)
