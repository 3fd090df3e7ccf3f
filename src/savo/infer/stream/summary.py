"""What a finished ``savo infer`` run writes last: ``calib.txt``, the top-view plot and
``summary.json``, from the per-frame records (read in one pass) and the engine's counts."""

from __future__ import annotations

import logging
from array import array
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from savo.infer.stream import writers
from savo.infer.stream.records import iter_records
from savo.infer.stream.run_files import (
    RECORDS,
    REFINED,
    REFINED_TUM,
    SPILL,
    StreamState,
    read_refined,
    write_refined_tum,
)

if TYPE_CHECKING:  # annotations only
    from savo.infer.stream.options import InferOptions

__all__ = [
    "RecordDigest", "read_records", "write_outputs", "road_scale_summary", "run_summary", "depth_summary", "SUMMARY_SOURCES",
    "trajectory_units", "records_units",
]

log = logging.getLogger(__name__)


def road_scale_summary(engine, camera_height: float) -> dict[str, Any]:
    """The ``ground_plane`` record of a geometric-pose run: the metres per depth unit from the
    road the two views triangulate, and how many steps took their length from it."""
    lengths = engine.length_counts
    steps = sum(lengths.values())
    if engine.metric_factor is None:
        log.warning("--camera-height: no road found in any of the %d steps; depth and trajectory stay in model units", steps)
    return {
        "method": "road triangulated by the geometric pose (savo.infer.engine.geometric_pose)",
        "camera_height_m": camera_height,
        "scale": engine.metric_factor,
        "frames": steps,
        "frames_fitted": lengths["road"],
        "step_lengths": dict(lengths),
    }



@dataclass
class RecordDigest:
    """What the summary and the plot need of ``frames.jsonl``, read in one pass (compact
    arrays, not the records: the memory of a long run's end stays small)."""

    poses: np.ndarray  # (N, 4, 4) positions only (identity rotations), metres when scaled
    ms: dict[str, np.ndarray]  # each stage's ms of every frame done
    sources: list[str]  # the first SUMMARY_SOURCES sources
    frames: int
    depth_sources: Counter = field(default_factory=Counter)  # where each written map came from
    depth_scale_sources: Counter = field(default_factory=Counter)
    depth_coverage: np.ndarray = field(default_factory=lambda: np.zeros(0))  # each frame's geometry share
    depth_scales: np.ndarray = field(default_factory=lambda: np.zeros(0))  # the learned-depth factor of each frame with one
    times: np.ndarray = field(default_factory=lambda: np.zeros(0))  # each frame's timestamp (s)


def read_records(out: Path, metric: float | None) -> RecordDigest:
    xyz: array = array("d")
    ms: dict[str, array] = {}
    sources: list[str] = []
    frames = 0
    depth_sources: Counter = Counter()
    depth_scale_sources: Counter = Counter()
    coverage: array = array("d")
    scales: array = array("d")
    times: array = array("d")
    for rec in iter_records(out / RECORDS):
        if "frame" not in rec:
            continue
        frames += 1
        depth = rec.get("depth")
        if depth is not None:
            depth_sources[depth["source"]] += 1
            depth_scale_sources[depth["scale_source"]] += 1
            coverage.append(depth["coverage"])
            if depth["scale_source"] != "none":  # a scale from points (this frame's or the last)
                scales.append(depth["scale"])
        pose = rec["pose"]
        xyz.extend((pose[3], pose[7], pose[11]))
        times.append(rec["t"])
        for k, v in rec["ms"].items():
            ms.setdefault(k, array("d")).append(v)
        if len(sources) < SUMMARY_SOURCES:
            sources.append(rec["source"])
    poses = np.tile(np.eye(4), (frames, 1, 1))
    poses[:, :3, 3] = np.frombuffer(xyz, dtype=np.float64).reshape(frames, 3) * (metric or 1.0)
    return RecordDigest(poses, {k: np.frombuffer(v, dtype=np.float64) for k, v in ms.items()}, sources, frames,
                        depth_sources, depth_scale_sources, np.frombuffer(coverage, dtype=np.float64),
                        np.frombuffer(scales, dtype=np.float64), np.frombuffer(times, dtype=np.float64))


def depth_summary(engine, stream: StreamState, records: RecordDigest, camera_height: float | None) -> dict[str, Any]:
    """The ``depth`` record of the summary: the written maps' size and units, where they
    came from, how much of them the geometry covered."""
    fused = stream.depth_fused
    if fused:
        units = ("metres, frame by frame: each map scaled to its frame's points triangulated with the metric steps"
                 if camera_height is not None and stream.metric is not None
                 else "the trajectory's units, frame by frame: each map scaled to its frame's points triangulated with the steps")
    elif stream.metric is not None:
        units = "metres: the learned depth times the stream's ground-plane scale (ground_plane)"
    else:
        units = "monocular: the learned depth in the model's units x depth_scale"
    cov = records.depth_coverage
    out: dict[str, Any] = {
        "size": None if stream.native_hw is None else list(stream.native_hw),
        "method": "learned depth fused with the geometric stage's triangulation (savo.geometry.depth_fusion)"
        if fused else "learned depth, resized bilinearly to the native size",
        "units": units,
        "sources": dict(records.depth_sources),
        "scale_sources": dict(records.depth_scale_sources),
        "frames_without_geometry": int(records.depth_sources.get("learned", 0)),
        "frames_without_geometry_note": "the learned depth, scaled as the last frame with points (scale_sources: last), "
        "or, before the first such frame, written again with its scale (frames_rescaled)",
        "frames_rescaled": stream.depth_rescaled,
        "coverage_median": round(float(np.median(cov)), 4) if len(cov) else None,
        "coverage_note": "the share of a map that is at least half geometry (median over the frames)",
    }
    scales = records.depth_scales[records.depth_scales > 0]
    if fused and len(scales) > 1:
        out["scale_median"] = float(np.median(scales))
        out["scale_spread"] = round(float(np.std(np.log(scales))), 4)  # std of the per-frame log factor
    return out


def trajectory_units(metric: float | None, depth_scale: float) -> str:
    """The unit of the trajectory files and the plot: ``m`` once a metric scale was found
    (``metric``: the ground plane's or the road's; the network's steps scaled by it, or the
    geometric steps in metres), else ``model units`` (times ``depth_scale`` when it is not 1)."""
    if metric is not None:
        return "m"
    return "model units" if depth_scale == 1.0 else f"model units x {depth_scale:g}"


def records_units(engine, stream: StreamState) -> str:
    """What the poses of ``frames.jsonl`` are in (``units_of_records``): the engine's
    trajectory as it ran. With the network's pose the ground-plane scale comes after the
    stream and goes into the trajectory files only; with the geometric pose and a camera
    height the engine's own steps are metres already."""
    model = f"model units x depth_scale of the engine ({engine.depth_scale:g})"
    if stream.metric is None:
        return f"{RECORDS} poses: {model}, as the trajectory files"
    if engine.camera_height is None:
        return (f"{RECORDS} poses: {model}, before the ground-plane scale (x {stream.trajectory_scale:g} in the "
                "trajectory files, which are metres)")
    return (f"{RECORDS} poses: metres, as the trajectory files: the geometric steps' lengths from the road "
            f"(ground_plane), a declined step's (fallback:*, the network's step) times the road's metres per depth "
            f"unit; only the steps before the first road fit are in {model}")


def write_outputs(opts: InferOptions, out: Path, engine, stream: StreamState, records: RecordDigest) -> dict[str, str]:
    """calib.txt, the refined trajectory's TUM file and the top-view plot (the other
    trajectories are written already); the names of the outputs in OUT by kind."""
    outputs = {"depth": "depth/", "trajectory_kitti": "trajectory_kitti.txt", "trajectory_tum": "trajectory_tum.txt",
               "trajectory_refined": REFINED, "records": RECORDS}
    if opts.save_npy:
        outputs["depth_npy"] = "depth_npy/"
    if opts.colormap:
        outputs["depth_color"] = "depth_color/"
    K = engine.native_intrinsics  # the depth maps' size: the native one
    if K is not None:
        writers.write_calib(out / "calib.txt", K)
        outputs["calib"] = "calib.txt"
    refined = read_refined(out) if engine.refine else None  # read once: the TUM file and the plot
    if refined is not None and write_refined_tum(out, refined, records.times):
        outputs["trajectory_refined_tum"] = REFINED_TUM
    if opts.plot and records.frames:
        title = f"{Path(str(opts.input)).name}: {records.frames} frames"
        units = trajectory_units(stream.metric, engine.depth_scale)
        writers.plot_top_view(out / "trajectory_top.png", records.poses, title=title, units=units, refined=refined)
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
        "refinement": {"keyframe_gap": engine.refinement_settings.gap, "stretches": dict(engine.refine_counts)}
        if engine.refine else None,
    }


#: Source names listed in summary.json at most (every one is in frames.jsonl).
SUMMARY_SOURCES = 1000


def _record_medians(records: RecordDigest) -> dict[str, float]:
    """Median ms of each stage over the frames done after the first (the warm-up)."""
    return {k: float(np.median(v[1:] if len(v) > 1 else v)) for k, v in sorted(records.ms.items())}


def _stream_summary(source, stream: StreamState, records: RecordDigest) -> dict[str, Any]:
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


def _with_check(record: dict[str, Any] | None, engine, frames: int) -> dict[str, Any] | None:
    """The intrinsics' record with the calibration check's (``check``: what the video's motion
    shows against them, :mod:`savo.infer.engine.calibration_check`) where it ran."""
    if record is None or engine.calibration_check is None:
        return record
    return {**record, "check": engine.calibration_check.record(frames)}


def engine_intrinsics(engine) -> dict[str, Any] | None:
    """The record of intrinsics the engine found itself (a live source's warm-up, or the
    estimate that replaced a prior during the run), or None."""
    cal, K = engine.calibration, engine.native_intrinsics
    if cal is None or K is None:
        return None
    from savo.infer.engine.self_calibration import intrinsics_record  # lazy: it loads OpenCV and torch

    record = intrinsics_record(K, cal.estimate.source, cal)
    if engine.warm_up_resolved is not None:  # the warm-up frames solved again for the refined trajectory
        record["warm_up_resolved"] = engine.warm_up_resolved
    return record


def run_summary(
    opts: InferOptions, source, engine, checkpoint, stream: StreamState, outputs: dict[str, str], records: RecordDigest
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
        "units_of_records": records_units(engine, stream),
        "depth_scale": engine.depth_scale * stream.metric if scaled else engine.depth_scale,
        "lstm_window": engine.lstm_window,
        "pose": _pose_summary(engine),
        "precision": engine.precision,
        "precision_reason": engine.precision_reason,
        "intrinsics": _with_check(stream.intrinsics or engine_intrinsics(engine), engine, stream.new_frames),
        "intrinsics_network": None if engine.intrinsics is None else engine.intrinsics.tolist(),
        "intrinsics_native": None if engine.native_intrinsics is None else engine.native_intrinsics.tolist(),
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
    summary["depth"] = depth_summary(engine, stream, records, opts.camera_height)
    if ground_fit is not None:
        summary["ground_plane"] = ground_fit
    return summary
