"""The options of ``savo infer`` (:class:`InferOptions`) and their checks, made before any
work so that a user error fails at once, naming the flag."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from savo.errors import ArgumentError, SavoError

if TYPE_CHECKING:  # annotations only (the engine loads torch)
    from savo.infer.engine.precision import Precision

__all__ = ["InferOptions", "check_infer_arguments", "check_device", "check_pose_mode", "check_camera_height"]


@dataclass
class InferOptions:
    """Arguments of :func:`infer_to_folder` (the ``savo infer`` flags).

    ``checkpoint`` None: the shipped default weights (:func:`savo.weights.default_checkpoint`).
    ``pose``: ``geometric`` (default: essential matrix of the dense flow, length from the
    learned depth; :mod:`savo.infer.engine.geometric_pose`) or ``network`` (PoseMaskNet).
    ``camera_height`` (metres): depth and trajectory in metres. With the geometric pose each
    step's length comes from the height of the road the two views triangulate; with the
    network's, from the ground plane fitted in the predicted depth
    (:mod:`savo.infer.stream.ground_scale`). Needs the intrinsics, excludes ``depth_scale``.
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
    precision: Precision = "auto"  # auto | fp32 | bf16 (savo.infer.engine.odometry.choose_precision)
    pose: str = "geometric"  # geometric | network (savo.infer.engine.geometric_pose.POSE_MODES)
    resume: bool = False  # continue the run stopped in ``out`` (savo.infer.stream.run_files)
    max_seconds: float | None = None  # stop after this many seconds of the stream (a live source)
    read_timeout: float = 10.0  # seconds a live source may go without a frame before it counts as stalled
    skip_duplicates: bool = True  # skip blank frames and frames repeating the last one (savo.infer.stream.frame_screen)
    fuse_depth: bool = True  # with the geometric pose: each map fused with the geometry (savo.infer.engine.depth_stage)
    refine: bool = True  # with the geometric pose: the keyframe refinement (savo.infer.engine.refinement)
    fine_flow: bool = False  # the geometric stage's flows down to the finest level (savo.infer.engine.odometry.fine_flow_settings)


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
    check_camera_height(opts.camera_height, opts.calib, opts.fx, scale, opts.pose)
    check_pose_mode(opts.pose)
    check_device(opts.device)


def check_pose_mode(pose: str) -> None:
    """ArgumentError for a ``--pose`` that is not one of :data:`savo.infer.engine.geometric_pose.POSE_MODES`."""
    from savo.infer.engine.geometric_pose import POSE_MODES

    if pose not in POSE_MODES:
        raise ArgumentError(f"--pose must be one of {', '.join(POSE_MODES)}, got {pose!r}")


def check_camera_height(height: float | None, calib, fx, depth_scale: float = 1.0, pose: str = "geometric") -> None:
    """ArgumentError for a ``--camera-height`` that is not a positive number of metres, that
    comes with the network's pose but without intrinsics (its ground plane is found by
    back-projecting the depth with K; the geometric pose calibrates a camera without them,
    :mod:`savo.infer.stream.calibration`) or together with ``--scale``."""
    if height is None:
        return
    if not (isinstance(height, (int, float)) and math.isfinite(height) and height > 0):
        raise ArgumentError(f"--camera-height must be a positive number of metres, got {height}")
    if calib is None and fx is None and pose != "geometric":
        raise ArgumentError(
            "--camera-height with --pose network needs the camera intrinsics (--calib FILE or --fx F [--cx X --cy Y]): "
            "the ground plane is found by back-projecting the predicted depth"
        )
    if depth_scale != 1.0:
        raise ArgumentError("give --scale or --camera-height, not both (--camera-height finds the scale itself)")
