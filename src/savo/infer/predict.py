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
from collections import Counter, OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Sequence

import numpy as np

from savo import weights
from savo.errors import ArgumentError, DataError, SavoError
from savo.eval.velodyne import read_eigen_test_files, split_file
from savo.infer import writers
from savo.infer.ground_scale import DepthSpill, GroundScale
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
) -> np.ndarray | None:
    """K (3, 3) of the input frames (native size ``image_hw``) from a calib file or fx/fy/cx/cy.

    ``calib``: a KITTI calib file (P2 / P_rect_02, else P0 / P_rect_00) or 9 / 12 numbers
    (:func:`savo.data.folder.read_intrinsics_file`). ``fy`` defaults to ``fx``, ``cx`` / ``cy``
    to the image centre ``(w-1)/2``, ``(h-1)/2``. Neither: None (inference runs without K).
    """
    manual = [v is not None for v in (fx, fy, cx, cy)]
    if calib is not None and any(manual):
        raise SavoError("give either --calib FILE or --fx/--fy/--cx/--cy, not both")
    if calib is not None:
        from savo.data.folder import read_intrinsics_file

        return read_intrinsics_file(calib)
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
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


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
    """Run the online engine over a video / image folder and write every output.

    Returns the summary (also written to ``OUT/summary.json``). Raises SavoError for a
    missing or unreadable input or checkpoint, naming the file.
    """
    out = Path(opts.out)
    source = _open_input(opts, out)  # arguments, input, output folder and calib file first
    checkpoint, engine = _load_engine(opts)
    stream = _run_stream(opts, out, source, engine)  # depth maps written, trajectory kept
    outputs = _write_outputs(opts, out, engine, stream.poses, source.fps)
    summary = _summary(opts, source, engine, checkpoint, stream, outputs)
    writers.write_summary(out / "summary.json", summary)
    return summary


@dataclass
class _Stream:
    """What :func:`_run_stream` kept of a stream: frame names, timings, trajectory, ground fit."""

    names: list[str]
    read_ms: list[float]
    write_ms: list[float]
    native_hw: tuple[int, int] | None
    poses: np.ndarray  # (N, 4, 4) camera-to-world, in metres when a ground fit scaled it
    ground_fit: dict[str, Any] | None
    wall_s: float  # seconds of the stream loop (and of the rescaled depth writes)


def _open_input(opts: InferOptions, out: Path):
    """Check the arguments, open the input (a video or image source), check the output path
    and read the calib file, so that a user error fails before the model loads."""
    from savo.infer.video_source import open_source

    check_infer_arguments(opts)
    source = open_source(opts.input, max_frames=opts.max_frames, fps=opts.fps)  # checks the input first
    if out.exists() and not out.is_dir():
        raise DataError(out, "output path exists and is not a folder")
    if opts.calib is not None:  # a bad calib file fails before the model loads
        resolve_intrinsics(opts.calib, opts.fx, opts.fy, opts.cx, opts.cy, (1, 1))
    return source


def _load_engine(opts: InferOptions):
    """(the checkpoint used: ``opts.checkpoint`` or the shipped default weights, the engine)."""
    checkpoint = opts.checkpoint
    if checkpoint is None:
        checkpoint = weights.default_checkpoint()
    engine = _engine(
        checkpoint, opts.device, depth_scale=opts.depth_scale, lstm_window=opts.lstm_window, precision=opts.precision,
        pose=opts.pose, camera_height=opts.camera_height if opts.pose == "geometric" else None,
    )
    if opts.pose == "geometric" and engine.device.type == "cpu":
        from savo.infer.odometry import give_geometry_a_core

        give_geometry_a_core()
    return checkpoint, engine


def _run_stream(opts: InferOptions, out: Path, source, engine) -> _Stream:
    """Every frame through the engine; its depth map written at once, or (``camera_height``)
    kept in a temporary file until the ground plane of the whole stream gives the metric
    scale, then written scaled (with the network's pose, the trajectory scaled too; the
    geometric pose's steps are in metres already)."""
    ground = spill = None
    road = opts.camera_height is not None and engine.camera_height is not None
    if opts.camera_height is not None:
        # Depth maps wait in a temporary file until the scale of the whole stream is known.
        spill = DepthSpill(out)
        ground = None if road else GroundScale(opts.camera_height)

    names: list[str] = []
    read_ms: list[float] = []
    write_ms: list[float] = []
    native_hw = None
    start = time.perf_counter()
    frames = iter(source)
    bar = _progress(None, source.expected_frames, "infer", opts.progress)
    try:
        while True:
            t0 = time.perf_counter()
            frame = next(frames, None)
            if frame is None:
                break
            t1 = time.perf_counter()
            if native_hw is None:
                native_hw = frame.image.shape[:2]
                K = resolve_intrinsics(opts.calib, opts.fx, opts.fy, opts.cx, opts.cy, native_hw)
                if K is not None:
                    engine.set_intrinsics(K, native_hw)
            result = engine.process(frame.image)
            t2 = time.perf_counter()
            if spill is None:
                writers.write_depth_frame(out, result.index, result.depth, save_npy=opts.save_npy, colormap=opts.colormap)
            else:
                if ground is not None:
                    ground.add(result.depth, engine.intrinsics)
                spill.write(result.depth)
            write_ms.append(1000.0 * (time.perf_counter() - t2))
            read_ms.append(1000.0 * (t1 - t0))
            names.append(frame.name)
            bar.update(1)
        poses = engine.trajectory
        ground_fit = None
        if ground is not None:
            ground_fit = ground.result()
            poses = poses.copy()
            poses[:, :3, 3] *= ground_fit["scale"] or 1.0
            write_ms = _write_scaled_depths(opts, out, spill, ground_fit["scale"] or 1.0)
        elif road:
            ground_fit = _road_scale_summary(engine, opts.camera_height)
            write_ms = _write_scaled_depths(opts, out, spill, ground_fit["scale"] or 1.0)
    finally:
        bar.close()
        if spill is not None:
            spill.close()
    return _Stream(names, read_ms, write_ms, native_hw, poses, ground_fit, time.perf_counter() - start)


def _road_scale_summary(engine, camera_height: float) -> dict[str, Any]:
    """The ``ground_plane`` record of a geometric-pose run: the metres per depth unit from the
    road the two views triangulate, and how many steps took their length from it."""
    sources = engine.length_sources
    if engine.metric_factor is None:
        log.warning(
            "--camera-height: no road found in any of the %d steps; depth and trajectory stay in model units", len(sources)
        )
    return {
        "method": "road triangulated by the geometric pose (savo.infer.geometric_pose)",
        "camera_height_m": camera_height,
        "scale": engine.metric_factor,
        "frames": len(sources),
        "frames_fitted": sum(1 for s in sources if s == "road"),
        "step_lengths": dict(Counter(sources)),
    }


def _write_scaled_depths(opts: InferOptions, out: Path, spill, metric: float) -> list[float]:
    """Write the depth maps of ``spill`` scaled by ``metric``; their write times (ms)."""
    write_ms = []
    for i, depth in enumerate(spill.frames()):
        t2 = time.perf_counter()
        writers.write_depth_frame(out, i, depth * np.float32(metric), save_npy=opts.save_npy, colormap=opts.colormap)
        write_ms.append(1000.0 * (time.perf_counter() - t2))
    return write_ms


def _write_outputs(opts: InferOptions, out: Path, engine, poses: np.ndarray, fps: float) -> dict[str, str]:
    """Trajectory files (KITTI and TUM), calib.txt, the top-view plot; their names in OUT by kind."""
    paths = writers.write_trajectory_files(out, poses, fps)
    outputs = {"depth": "depth/", "trajectory_kitti": paths["kitti"].name, "trajectory_tum": paths["tum"].name}
    if opts.save_npy:
        outputs["depth_npy"] = "depth_npy/"
    if opts.colormap:
        outputs["depth_color"] = "depth_color/"
    if engine.intrinsics is not None:
        writers.write_calib(out / "calib.txt", engine.intrinsics)
        outputs["calib"] = "calib.txt"
    if opts.plot:
        writers.plot_top_view(out / "trajectory_top.png", poses, title=f"{Path(opts.input).name}: {len(poses)} frames")
        outputs["trajectory_plot"] = "trajectory_top.png"
    return outputs


def _pose_summary(engine) -> dict[str, Any]:
    """Where the steps' poses came from: the mode asked for and a count per source."""
    return {
        "mode": engine.pose_mode,
        "geometric": engine.uses_geometry,
        "sources": dict(Counter(engine.pose_sources[1:])),
        "step_lengths": dict(Counter(engine.length_sources)),
    }


def _summary(opts: InferOptions, source, engine, checkpoint, stream: _Stream, outputs: dict[str, str]) -> dict[str, Any]:
    """The summary of the run (``OUT/summary.json``): input, sizes, timings, scale, model, outputs."""
    poses, ground_fit, wall = stream.poses, stream.ground_fit, stream.wall_s
    stages = engine.median_timings(skip_first=1)
    skip = 1 if len(stream.read_ms) > 1 else 0
    stages["read"] = float(np.median(stream.read_ms[skip:]))
    stages["write"] = float(np.median(stream.write_ms[skip:]))
    cfg = engine.cfg
    # A run folder keeps its resolved config beside checkpoints/.
    run_config = Path(checkpoint).resolve().parent.parent / "config.yaml"
    scaled = ground_fit is not None and ground_fit["scale"] is not None
    summary = {
        "frames": len(poses),
        "input": str(opts.input),
        "input_kind": source.kind,
        "fps": source.fps,
        "native_size": list(stream.native_hw),
        "network_size": [engine.height, engine.width],
        "device": str(engine.device),
        "ms_per_frame": {k: round(v, 3) for k, v in stages.items()},
        "ms_per_frame_note": "medians over frames after the first; 'total' is the engine step (preprocess..refine), "
        "read/write are decoding the input and writing the outputs",
        "throughput_fps": round(len(poses) / wall, 3) if wall > 0 else None,
        "path_length": writers.path_length(poses),
        "units": "metres: scaled so that the fitted ground plane is camera_height below the camera (ground_plane)"
        if scaled
        else "monocular: depth and translation share one unknown scale (model units x depth_scale)",
        "depth_scale": engine.depth_scale * ground_fit["scale"] if scaled else engine.depth_scale,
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
        "sources": stream.names,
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
