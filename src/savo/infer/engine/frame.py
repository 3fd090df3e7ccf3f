"""What the engine gives for one frame (:class:`FrameResult`), the names of its stage timings,
and the images it accepts (:func:`to_uint8_rgb`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from savo.errors import ArgumentError

__all__ = ["FrameResult", "STAGES", "to_uint8_rgb"]


#: Stage names of :attr:`Odometry.timings` (ms per frame), in pipeline order: ``preprocess``
#: (resize, grey, tensor), ``flow`` (the optical flow; with ``overlap_flow``, its wall time on a
#: second thread beside DepthNet's encoder), ``encoder`` (FlowEncoder), ``depth`` (DepthNet; its
#: decoder only when the encoder overlapped the flow), ``pose`` (PoseMaskNet pose head), ``lstm``
#: (the rest of the model step: one CodeLSTM step and the pose-vector-to-matrix glue),
#: ``geometry`` (the geometric stage's flow and essential matrix, on its own thread: wall time
#: beside the networks; 0 with ``pose="network"``), ``road`` (the road's flow of
#: ``camera_height``, on whichever thread took it; 0 without), ``scale`` (the geometric step's
#: length from the depth, the road's height, and its checks), ``fusion`` (the depth stage, the
#: native-size resize included), ``total``. Network stages are measured with forward hooks on the
#: model's components; on CUDA each boundary synchronises the device, so the stage times are the
#: GPU's, not the launch times.
STAGES = ("preprocess", "flow", "encoder", "lstm", "depth", "pose", "geometry", "road", "scale", "fusion", "total")


@dataclass
class FrameResult:
    """Everything one :meth:`Odometry.process` call produced.

    Attributes:
        index: frame number in the stream (0 for the first frame after a reset).
        image: (h, w, 3) uint8 RGB, the frame at network size (what the network saw).
        depth: (h, w) float32 depth, network depth times ``depth_scale``.
        disp: (h, w) float32 network disparity ``1 / network depth`` (no ``depth_scale``).
        pose: (4, 4) float64 camera-to-world pose of this frame (pose[0] = identity).
        relative: (4, 4) float64 ``T_{t-1}_t`` (points of this frame -> previous frame,
            translation times ``depth_scale``) from ``pose_source``, None for the first frame.
        pose_vec: (6,) float32 raw ``[rx, ry, rz, tx, ty, tz]`` of ``T_{t-1}_t`` (unscaled),
            None for the first frame.
        code: (D,) float32 refined code c'_t of this frame, None without codes.
        network_relative: (4, 4) float64 the network's own ``T_{t-1}_t`` (translation
            times ``depth_scale``), None for the first frame.
        pose_source: where ``relative`` came from: ``first`` (frame 0), ``network``
            (PoseMaskNet), ``geometric`` (essential matrix of the dense flow, scaled by the
            learned depth), ``stationary`` (no parallax: identity), or ``fallback:REASON``
            (the geometric stage declined the frame and the network's pose was used).
        inliers: correspondences that supported the geometric pose (0 where it did not run).
        length_source: where the step's length came from (``depth``, ``relative``, ``road``,
            ``network``; ``none`` without a step or a translation: ``GeometricStep.length_source``).
        depth_native: (H0, W0) float32 depth at the input's native size, in the trajectory's
            units (metres with ``camera_height``): fused with the geometry where the
            geometric stage runs (:mod:`savo.infer.engine.depth_stage`), else ``depth``
            resized bilinearly. None only for a stand-in engine.
        depth_source: ``fused`` | ``learned`` (:class:`~savo.infer.engine.depth_stage.DepthFrame`).
        depth_coverage: share of the native map that is at least half geometry.
        depth_factor: the factor from the network's depth to ``depth_native``'s units.
        depth_scale_source: ``frame`` | ``last`` | ``none`` (:class:`~savo.infer.engine.depth_stage.DepthFrame`).
        refined: ``(frame, T_{frame-1}_frame)`` of the frames whose keyframe stretch closed
            at this frame (this one and the one or two before it; the stream's first frame:
            the identity): the
            refined trajectory's steps in frame order (:mod:`savo.infer.engine.refinement`;
            the online steps where the refinement is off or kept them).
    """

    index: int
    image: np.ndarray
    depth: np.ndarray
    disp: np.ndarray
    pose: np.ndarray
    relative: np.ndarray | None
    pose_vec: np.ndarray | None
    code: np.ndarray | None = None
    network_relative: np.ndarray | None = None
    pose_source: str = "network"
    inliers: int = 0
    length_source: str = "none"
    depth_native: np.ndarray | None = None
    depth_source: str = "learned"
    depth_coverage: float = 0.0
    depth_factor: float = 1.0
    depth_scale_source: str = "none"
    refined: tuple = ()


def to_uint8_rgb(image: Any) -> np.ndarray:
    """Accept (H, W, 3) / (H, W) numpy (uint8, or float in [0, 1]) or a torch tensor
    (3, H, W) / (1, 3, H, W) / (H, W, 3) (uint8, or float in [0, 1]); return (H, W, 3) uint8."""
    if isinstance(image, torch.Tensor):
        t = image.detach()
        if t.dim() == 4 and t.shape[0] == 1:
            t = t[0]
        if t.dim() == 3 and t.shape[0] in (1, 3) and t.shape[-1] not in (1, 3):
            t = t.permute(1, 2, 0)
        image = t.cpu().numpy()
    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    if arr.ndim != 3 or arr.shape[2] != 3 or min(arr.shape[:2]) < 2:
        raise ArgumentError(f"an image must be (H, W, 3) RGB (or a (3, H, W) tensor), got shape {arr.shape}")
    if arr.dtype == np.uint8:
        return np.ascontiguousarray(arr)
    if np.issubdtype(arr.dtype, np.floating):
        if not np.all(np.isfinite(arr)):
            raise ArgumentError("image contains NaN or infinite values")
        # Training reads 8-bit files; quantising keeps the flow input identical.
        return np.clip(np.rint(arr * 255.0), 0, 255).astype(np.uint8)
    if np.issubdtype(arr.dtype, np.integer) and arr.min(initial=0) >= 0 and arr.max(initial=0) <= 255:
        return arr.astype(np.uint8)
    raise ArgumentError(f"image must be uint8 or float in [0, 1], got dtype {arr.dtype}")
