"""Online visual odometry with a trained savo model: one frame in, depth and pose out.

>>> vo = savo.Odometry.from_checkpoint("run/checkpoints/best.pt", device="cpu")
>>> for rgb in frames:                      # (H, W, 3) uint8 RGB at any resolution
...     depth, pose = vo.step(rgb)          # (h, w) float32, (4, 4) float64
>>> vo.trajectory                           # (N, 4, 4) camera-to-world, pose[0] = I

:meth:`Odometry.process` is the composition of the engine's stages, each in its own module:

1. the frame is checked against the stream (:mod:`savo.infer.engine.frame`: every frame of
   a stream has the size of the first);
2. with ``pose="geometric"`` (the default) and the intrinsics known, the geometric stage
   (:mod:`savo.infer.engine.geometric_pose`) observes the native-size grey frame on the
   worker thread (:mod:`savo.infer.engine.threads`): the essential matrix of a dense flow
   at a finer resolution gives the rotation and the direction;
3. meanwhile the networks run here (:mod:`savo.infer.engine.networks`: the training resize,
   the optical flow, FlowEncoder, CodeLSTM, DepthNet, PoseMaskNet's pose head), and with
   ``camera_height`` the geometric stage's road flow (:mod:`savo.infer.engine.road_scale`)
   on whichever thread is free first: it waits on the worker behind the pose flow and is
   taken back here when the networks finish before the worker has begun it;
4. the step's pose: the geometric stage decides with the new frame's predicted depth (the
   step's length) and the network's pose (its fallback where it declines a pair,
   ``fallback:REASON``); ``pose="network"`` is the paper's PoseMaskNet pose for every step;
5. the trajectory accumulates as ``pose[t] = pose[t-1] @ T_{t-1}_t`` (float64) in the
   stream's history (:mod:`savo.infer.engine.history`);
   :attr:`Odometry.network_trajectory` is the chain of the network's own steps (equal to
   :attr:`Odometry.trajectory` with ``pose="network"``);
6. the depth at the native size (:attr:`FrameResult.depth_native`): with the geometric stage
   (and ``fuse_depth``, the default) the learned depth scaled to the points the pair's flow
   and step triangulate and fused with them (:mod:`savo.infer.engine.depth_stage`), in the
   trajectory's units frame by frame; otherwise the learned depth resized.

**Precision** (``precision``, :mod:`savo.infer.engine.precision`): ``fp32``, ``bf16`` or
``auto`` (bf16 where the hardware makes it faster); :attr:`Odometry.precision` says which and why.

**Scale.** A monocular model recovers depth and translation only up to one unknown
global scale: the returned depth is the network's depth in [min_depth, max_depth] "metres"
of the training data, and translations are in the same units (view synthesis ties the two
together during training). Over a stream the scale may also drift. Give ``depth_scale``
(e.g. from a known camera height or a ground-truth median ratio) to multiply both the depth
and the translations; the rotations are scale-free. With ``camera_height`` the geometric
steps come out in metres (the road's plane, :mod:`savo.infer.engine.road_scale`).

**Intrinsics.** The networks take no camera intrinsics: depth and pose are predicted from
the images alone. K is needed by the geometric pose, the depth fusion, ``calib.txt`` and the
back-projection of the depth; pass the intrinsics of the input images at their native size as
``K`` (:attr:`Odometry.intrinsics` gives them at the network size). Without ``K`` (and with
``self_calibrate``) the stream calibrates itself (:mod:`savo.infer.engine.self_calibration`):
the network's pose until the estimate settles, the geometric pose with the estimate after.

Stage timings (ms per frame, :attr:`Odometry.timings`): :data:`savo.infer.engine.frame.STAGES`.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from savo.checkpoint_io import load_model
from savo.data.flow import to_grey
from savo.errors import ArgumentError, DataError
from savo.geometry import resize_intrinsics
from savo.geometry.depth_fusion import FusionSettings, resize_depth
from savo.geometry.lens import check_distortion, undistort_image, undistortion_maps
from savo.infer.engine.calibration_check import CalibrationCheck
from savo.infer.engine.depth_stage import TRUSTED_STEPS, DepthFrame, DepthStage
from savo.infer.engine.frame import STAGES, FrameResult, to_uint8_rgb
from savo.infer.engine.geometric_pose import (
    FINE_FLOW,
    POSE_MODES,
    GeometricPose,
    GeometricPoseSettings,
    TwoViewObservation,
    texture_gradient,
)
from savo.infer.engine.history import StreamHistory
from savo.infer.engine.known_flows import KnownFlows
from savo.infer.engine.networks import NetworkFrame, NetworkStage
from savo.infer.engine.precision import PRECISIONS, Precision, choose_precision
from savo.infer.engine.refinement import KeyframeRefinement, RefinementSettings
from savo.infer.engine.road_scale import RoadTrack
from savo.infer.engine.self_calibration import Calibration, SelfCalibrationStage, StreamCalibration, WarmUp
from savo.infer.engine.threads import Worker, give_geometry_a_core
from savo.infer.engine.warm_up_frames import WarmUpFrame, WarmUpFrames
from savo.io.camera_file import DISTORTION_COUNTS

log = logging.getLogger(__name__)

__all__ = [
    "Odometry", "FrameResult", "STAGES", "PRECISIONS", "Precision", "choose_precision", "POSE_MODES", "give_geometry_a_core",
    "fine_flow_settings",
]


def fine_flow_settings() -> dict:
    """The :class:`Odometry` keyword arguments of ``savo infer --fine-flow``: the geometric
    stage's :data:`~savo.infer.engine.geometric_pose.FINE_FLOW`, and the depth fusion's
    corrections spread half as far (``spread_px`` 6: the finer flow's measurements are less
    noisy, so fewer neighbours need to agree; measured on seq 06, docs/experiments/real_video.md,
    "The pair flows down to the finest level")."""
    return {"geometry": GeometricPoseSettings(**FINE_FLOW), "fusion": FusionSettings(spread_px=6.0)}


class Odometry:
    """Streaming depth + visual odometry engine around a :class:`SequenceModel`.

    Args:
        model: a SequenceModel (put in eval mode and moved to ``device`` here).
        cfg: its Config (network size ``cfg.data.height x cfg.data.width``).
        device: torch device; None: the model's.
        K: (3, 3) intrinsics of the input frames at their native size, or None.
        K_image_hw: (h0, w0) size K belongs to; None: the size of the first frame.
        distortion: the lens's OpenCV distortion coefficients (with ``K``): every frame is
            undistorted first (:meth:`set_intrinsics`).
        depth_scale: multiplies the depth and the translations (monocular scale).
        lstm_window: None (default): the CodeLSTM state is carried over the whole stream.
            N: the LSTM state is reset to zeros every N frames (the flow and the pose chain
            continue), so the LSTM never sees longer histories than in training
            (``cfg.data.seq_len`` frames a clip).
        checkpoint: where the model came from (for summaries).
        fold_batchnorm: fold the model's BatchNorm layers into the convolutions before them
            (:func:`savo.models.layers.fold_batchnorm`; same outputs up to rounding, faster).
            It changes ``model`` in place, so it is off here by default and on in
            :meth:`from_checkpoint`, whose model is the engine's own.
        pose: ``geometric`` (default; step 4 of the module docstring) or ``network``.
        geometry: settings of the geometric stage (None: its defaults).
        camera_height: metres above the road: the geometric steps come out in metres.
        history: None (default): :attr:`trajectory`, the per-frame sources and the timings
            hold every frame since :meth:`reset`. N: only the last N frames' (memory stays
            flat over an endless stream, ``savo infer`` writes every frame to disk);
            :attr:`frames` and the source counts still count them all.
        fuse_depth: with the geometric stage, fuse each frame's depth with the geometry (step
            6 of the module docstring; False: the learned depth, resized).
        check_intrinsics: with the geometric pose, the focal length the motion shows is
            compared with the one in use (:mod:`savo.infer.engine.calibration_check`): given
            intrinsics that disagree, or a zoom, are logged and in :attr:`calibration_check`.
        self_calibrate: with the geometric pose and no ``K``, the stream calibrates itself
            (:mod:`savo.infer.engine.self_calibration`): its first frames (the
            :class:`WarmUp` rule: up to 300, an estimate every 48 from the 48th) take the
            network's pose (``fallback:no_intrinsics``) while their flows are collected; from
            the frame whose estimate settles (or the 300th, with the stated prior where the
            motion never showed the focal length) the intrinsics are fixed and the geometric
            stage runs. The online trajectory goes on from the warm-up's steps (the
            intrinsics change once, and no pose jumps); with ``refine`` the last 96 warm-up
            frames are solved again by the geometric stage then
            (:mod:`savo.infer.engine.warm_up_frames`), and the refined trajectory has their
            geometric steps (:attr:`warm_up_resolved`). Where the warm-up ended with the
            prior (a straight start), the stream goes on estimating from the geometric
            stage's own flows (:class:`StreamCalibration`), and the first estimate that
            settles replaces the prior from the next frame on (:attr:`prior_replaced_at`;
            the same holds for ``K`` given with ``set_intrinsics(..., source="prior")``, as
            ``savo infer`` does after its warm-up). :attr:`calibration` holds the answer;
            :meth:`reset` keeps the intrinsics found (the same camera).
        warm_up: the warm-up's rule (None: :class:`WarmUp`'s defaults).
        fusion: settings of the fusion (None: its defaults).
        refine: with the geometric stage, the keyframe refinement
            (:mod:`savo.infer.engine.refinement`): every third frame the rotation since the
            last keyframe measured again with a finer flow on the worker thread; the refined
            steps come out in :attr:`FrameResult.refined` (:attr:`refined_trajectory`,
            :meth:`flush_refinement` at the end of a stream); :attr:`trajectory` stays online.
        refinement: its settings (None: :class:`RefinementSettings`' defaults).
    """

    def __init__(
        self,
        model: torch.nn.Module,
        cfg,
        *,
        device: str | torch.device | None = None,
        K: np.ndarray | None = None,
        K_image_hw: tuple[int, int] | None = None,
        distortion=None,
        depth_scale: float = 1.0,
        lstm_window: int | None = None,
        checkpoint: str | Path | None = None,
        precision: Precision = "auto",
        overlap_flow: bool = True,
        fold_batchnorm: bool = False,
        pose: str = "geometric",
        geometry: GeometricPoseSettings | None = None,
        camera_height: float | None = None,
        history: int | None = None,
        fuse_depth: bool = True,
        fusion: FusionSettings | None = None,
        self_calibrate: bool = True,
        warm_up: WarmUp | None = None,
        check_intrinsics: bool = True,
        refine: bool = True,
        refinement: RefinementSettings | None = None,
    ):
        if history is not None and history < 2:
            raise ArgumentError(f"history must be at least 2 frames (or None), got {history}")
        self.history = history
        self.camera_height = camera_height
        if pose not in POSE_MODES:
            raise ArgumentError(f"pose must be one of {', '.join(POSE_MODES)}, got {pose!r}")
        self.pose_mode = pose
        self.geometry_settings = geometry or GeometricPoseSettings()
        if lstm_window is not None and lstm_window < 1:
            raise ArgumentError(f"lstm_window must be at least 1 (or None), got {lstm_window}")
        if not (np.isfinite(depth_scale) and depth_scale > 0):
            raise ArgumentError(f"depth_scale must be a positive number, got {depth_scale}")
        if device is None:
            param = next(model.parameters(), None)
            device = param.device if param is not None else "cpu"
        self.device = torch.device(device)
        self.networks = NetworkStage(model, cfg, self.device, precision=precision, overlap_flow=overlap_flow,
                                     fold_batchnorm=fold_batchnorm, lstm_window=lstm_window)
        self.depth_scale = float(depth_scale)
        self.checkpoint = None if checkpoint is None else str(checkpoint)
        self._worker = Worker()
        self._geometry: GeometricPose | None = None
        self.refine = bool(refine)
        self.refinement_settings = refinement or RefinementSettings()
        self._refiner: KeyframeRefinement | None = None
        self.refine_counts: dict[str, int] = {}  # outcomes of the keyframe stretches (REFINE_OUTCOMES)
        self.fuse_depth = bool(fuse_depth)
        self.fusion_settings = fusion or FusionSettings()
        self._depth_stage: DepthStage | None = None
        self._seed_scale: float | None = None
        self._warned_no_K = False
        self._K_native: np.ndarray | None = None
        self._K_source = "given"
        self._K_hw: tuple[int, int] | None = None
        self._K_net: np.ndarray | None = None
        self.distortion: np.ndarray | None = None  # OpenCV coefficients of the lens (set_intrinsics)
        self._undistortion = None
        self.self_calibrate = bool(self_calibrate)
        self.warm_up = warm_up or WarmUp()
        self._calibrating: SelfCalibrationStage | None = None
        self.calibration: Calibration | None = None  # the self-calibration's answer, once adopted
        self._warm_frames: WarmUpFrames | None = None  # a live warm-up's frames, to be solved again
        self.warm_up_resolved: dict | None = None  # {"frames", "geometric", "seconds"} of that solve
        self._calibrating_on: StreamCalibration | None = None  # the prior's replacement as turns come
        self.prior_replaced_at: int | None = None  # the first frame with the estimate that replaced the prior
        self.check_intrinsics = bool(check_intrinsics)
        self.calibration_check: CalibrationCheck | None = None  # the stream's, with the geometric stage
        # Pair flows computed before the stream over its first frames (savo infer's warm-up):
        # the geometric stage takes them instead of computing them again.
        self.known_flows: KnownFlows | None = None
        if K is not None:
            self.set_intrinsics(K, K_image_hw, distortion)
        self.reset()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_checkpoint(
        cls, path: str | Path, device: str | torch.device = "cpu", *, fold_batchnorm: bool = True, **options
    ) -> "Odometry":
        """Load a ``savo-checkpoint/1`` file (:func:`savo.checkpoint_io.load_model`) into an
        engine; ``options`` are the keyword arguments of :class:`Odometry` (``K``, ``pose``,
        ``camera_height``, ...), and ``fold_batchnorm`` is on: the model is the engine's own.

        Raises SavoError naming the file when it is missing, corrupt or does not fit its config.
        """
        model, cfg = load_model(path, device)
        return cls(model, cfg, device=device, checkpoint=path, fold_batchnorm=fold_batchnorm, **options)

    def set_intrinsics(self, K: np.ndarray, image_hw: tuple[int, int] | None = None, distortion=None,
                       source: str = "given") -> None:
        """Intrinsics of the input frames (native size ``image_hw``; None: the first frame's);
        ``source``: ``given``, or ``estimated`` / ``prior`` where a self-calibration before the
        stream gave them (:attr:`intrinsics_source`).

        ``distortion``: the lens's OpenCV distortion coefficients (:mod:`savo.geometry.lens`;
        None or all zero: a pinhole camera). With them every frame is undistorted first, with
        the same K, and every output (depth, pose, :attr:`FrameResult.image`) is the pinhole
        camera's."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ArgumentError(f"intrinsics must be a finite 3x3 matrix with fx, fy > 0, got {K.tolist()}")
        d = None if distortion is None else np.asarray(distortion, dtype=np.float64).reshape(-1)
        if d is not None and not d.any():
            d = None
        if d is not None and (d.size not in DISTORTION_COUNTS or not np.isfinite(d).all()):
            raise ArgumentError(f"distortion must be {', '.join(map(str, DISTORTION_COUNTS))} finite OpenCV coefficients, "
                                f"got {d.tolist()}")
        self.distortion = d
        self._undistortion = None  # (native hw, cv2 maps), built at the first frame
        self._K_source = source
        self._K_native = K
        self._K_hw = None if image_hw is None else (int(image_hw[0]), int(image_hw[1]))
        self._K_net = None
        self._geometry = None
        self._depth_stage = None
        self._close_check()
        self._release_warm_up()  # intrinsics given during a warm-up: its frames keep their online steps
        self._end_stretch()  # the refinement starts again with the new intrinsics
        self._refiner = None
        if self._K_hw is not None:
            self._update_net_K(self._K_hw)

    def _update_net_K(self, native_hw: tuple[int, int]) -> None:
        self._K_hw = native_hw
        self._K_net = np.asarray(resize_intrinsics(self._K_native, native_hw, (self.height, self.width)), dtype=np.float64)

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Start a new stream: clears the LSTM state, the previous frame and the trajectory."""
        self.networks.reset()
        self._history = StreamHistory(self.history)
        self.last: FrameResult | None = None
        self._native_hw: tuple[int, int] | None = None
        self._calibrating = None  # a warm-up in progress starts again with the new stream
        self._warm_frames = None
        self._calibrating_on = None  # made again with the stream's geometric stage
        self._close_check()
        if self._geometry is not None:
            self._geometry.reset()
        if self._depth_stage is not None:
            self._depth_stage.reset()
        self._refining = None  # (future, steps) of the keyframe stretch being measured
        self._stretch: list[tuple[int, np.ndarray]] = []  # (frame, online step) since the last keyframe
        self._closed: list[tuple[int, np.ndarray]] = []  # refined steps not handed out yet
        self._refined_poses: list[np.ndarray] = []
        if self._refiner is not None:
            self._refiner.reset()

    def close(self) -> None:
        """Remove the timing hooks from the model (only needed when the model is reused)
        and stop the worker thread."""
        self.networks.close()
        self._worker.close()
        self._close_check()

    def _close_check(self) -> None:
        if self.calibration_check is not None:
            self.calibration_check.close()
        self.calibration_check = None

    # The networks' settings, read where the engine is used (savo infer, evaluation, export).
    model = property(lambda self: self.networks.model)
    cfg = property(lambda self: self.networks.cfg)
    height = property(lambda self: self.networks.height)
    width = property(lambda self: self.networks.width)
    precision = property(lambda self: self.networks.precision)
    precision_reason = property(lambda self: self.networks.precision_reason)
    uses_flow = property(lambda self: self.networks.uses_flow)
    flow_params = property(lambda self: self.networks.flow_params)
    overlap_flow = property(lambda self: self.networks.overlap_flow)
    folded_batchnorms = property(lambda self: self.networks.folded_batchnorms)
    lstm_window = property(lambda self: self.networks.lstm_window)

    @property
    def network_hw(self) -> tuple[int, int]:
        return self.height, self.width

    @property
    def intrinsics(self) -> np.ndarray | None:
        """(3, 3) K at the network size, or None (no K given, or its image size not yet known)."""
        return None if self._K_net is None else self._K_net.copy()

    @property
    def native_intrinsics(self) -> np.ndarray | None:
        """(3, 3) K at the stream's native size (that of :attr:`FrameResult.depth_native`), or
        None (no K given, or no frame yet)."""
        if self._K_native is None or self._native_hw is None:
            return None
        if self._K_hw is None or self._K_hw == self._native_hw:
            return self._K_native.copy()
        return np.asarray(resize_intrinsics(self._K_native, self._K_hw, self._native_hw), dtype=np.float64)

    @property
    def frames(self) -> int:
        """Frames processed since the last reset."""
        return self._history.frames

    @property
    def trajectory(self) -> np.ndarray:
        """(N, 4, 4) float64 camera-to-world poses of the frames so far (pose[0] = identity)."""
        return self._history.trajectory

    @property
    def network_trajectory(self) -> np.ndarray:
        """(N, 4, 4) float64 the trajectory of the network's own steps (equal to
        :attr:`trajectory` with ``pose="network"``)."""
        return self._history.network_trajectory

    @property
    def relative_poses(self) -> np.ndarray:
        """(N-1, 4, 4) float64 ``T_{t-1}_t`` of consecutive frames (translation times depth_scale)."""
        return self._history.relative_poses

    @property
    def pose_sources(self) -> list[str]:
        """:attr:`FrameResult.pose_source` of every frame so far (``first`` for frame 0)."""
        return list(self._history.sources)

    @property
    def source_counts(self):
        """Counter of the pose sources of every step since the reset."""
        return self._history.source_counts

    @property
    def length_counts(self):
        """Counter of the length sources of every step since the reset."""
        return self._history.length_counts

    @property
    def timings(self) -> dict:
        """Each stage's ms of the frames kept (:data:`STAGES`)."""
        return self._history.timings

    def median_timings(self, skip_first: int = 1) -> dict[str, float]:
        """Median ms per frame of each stage, leaving out the first ``skip_first`` frames (warm-up)."""
        return self._history.median_timings(skip_first)

    @property
    def metric_factor(self) -> float | None:
        """With ``camera_height``: metres per unit of the network's depth, from the road
        triangulated by the geometric stage (its running median; None before the first road
        fit, or without the stage). The steps of :attr:`trajectory` are already in metres."""
        return None if self._geometry is None else self._geometry.metric_factor

    @property
    def uses_geometry(self) -> bool:
        """Whether the geometric stage runs: ``pose="geometric"`` and the intrinsics given."""
        return self.pose_mode == "geometric" and self._K_native is not None

    def _geometric_stage(self, native_hw: tuple[int, int]) -> GeometricPose | None:
        """The stream's geometric stage (made at its first frame), None where it does not run."""
        if not self.uses_geometry:
            return None
        if self._geometry is None:
            K = self._K_native
            if self._K_hw is not None and self._K_hw != native_hw:
                K = np.asarray(resize_intrinsics(K, self._K_hw, native_hw), dtype=np.float64)
            self._geometry = GeometricPose(K, native_hw, self.geometry_settings, self.camera_height, self.known_flows)
            if self.refine:
                self._refiner = KeyframeRefinement(self._geometry.K, self.refinement_settings)
        if self._calibrating_on is None and self._K_source == "prior" and self.self_calibrate \
                and self.prior_replaced_at is None:
            self._calibrating_on = StreamCalibration(self._geometry.geometry_hw, native_hw)
        if self.check_intrinsics and self.calibration_check is None:
            g = self._geometry
            self.calibration_check = CalibrationCheck(g.K, g.geometry_hw, native_hw[1] / g.geometry_hw[1],
                                                      self.intrinsics_source or "given")
        if self.fuse_depth and self._depth_stage is None:
            self._depth_stage = DepthStage(self._geometry.K, native_hw, self.fusion_settings)
            self._depth_stage.seed_scale(self._seed_scale)
        return self._geometry

    @property
    def depth_measurements(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The last frame's measured depth and its log-depth standard deviation ((h, w) float32 each, at
        the depth stage's working size; NaN / inf where nothing was measured), in the
        trajectory's units: the triangulated (parallax and forward-backward checked) and carried
        points of :func:`savo.geometry.depth_fusion.fuse_frame`. None where the frame was not fused."""
        last = None if self._depth_stage is None else self._depth_stage.last
        return None if last is None else (last.measured, last.measured_sigma)

    @property
    def uses_fusion(self) -> bool:
        """Whether each frame's depth is fused with the geometry (the geometric stage runs and ``fuse_depth``)."""
        return self.fuse_depth and self.uses_geometry

    def seed_depth_scale(self, scale: float | None) -> None:
        """The depth stage starts from this scale (the learned depth's factor to the trajectory's
        units) until a frame's points give one: ``savo --resume`` passes the last frame's,
        so the maps' scale goes on where the stopped run left it."""
        self._seed_scale = scale
        if self._depth_stage is not None:
            self._depth_stage.seed_scale(scale)

    # ------------------------------------------------------------------ per frame
    def prepare(self, image: Any) -> np.ndarray:
        """Any accepted image -> (h, w, 3) uint8 RGB at the network size (the training resize)."""
        return self.networks.prepare(to_uint8_rgb(image))

    def flow_tensor(self, prev_grey: np.ndarray | None, grey: np.ndarray) -> torch.Tensor | None:
        """(1, 2, h, w) normalised optical flow F(prev, new) on the device; None = zeros."""
        return self.networks.flow_tensor(prev_grey, grey)

    def image_tensor(self, small: np.ndarray) -> torch.Tensor:
        """(h, w, 3) uint8 -> (1, 3, h, w) float32 in [0, 1] on the device (as the data loader)."""
        return self.networks.image_tensor(small)

    def step(self, image: Any) -> tuple[np.ndarray, np.ndarray]:
        """Process the next frame; returns (depth (h, w) float32, camera-to-world pose (4, 4) float64).

        ``image``: (H, W, 3) uint8 RGB numpy at any size (grey (H, W) is replicated), a
        float array in [0, 1], or a torch tensor (3, H, W) / (1, 3, H, W). Every frame of a
        stream must have the same native size (call :meth:`reset` between streams).
        The other outputs of this frame are in :attr:`last` (a :class:`FrameResult`).
        """
        result = self.process(image)
        return result.depth, result.pose

    def process(self, image: Any) -> FrameResult:
        """:meth:`step`, returning the whole :class:`FrameResult` (the stages of the module docstring)."""
        t0 = time.perf_counter()
        rgb = to_uint8_rgb(image)
        native_hw = self._check_stream(rgb)
        if self.distortion is not None:
            rgb = self._undistort(rgb, native_hw)
        grey = self._self_calibration_step(rgb, native_hw)
        geometry = self._geometric_stage(native_hw)
        if grey is None and geometry is not None:  # the warm-up made it where one runs
            grey = to_grey(rgb)
        observing = None if geometry is None else self._worker.submit(geometry.observe, grey)
        tracking = None if geometry is None or geometry.road is None else self._worker.submit(geometry.track_road, grey)
        keyframe = self._refiner is not None and geometry is not None and self._refiner.tick()
        refining = self._worker.submit(self._observe_keyframe, geometry, self._refiner, grey) if keyframe else None
        t_net = time.perf_counter()
        net = self.networks.run(rgb, self.frames, worker=self._worker if observing is None else None)
        # The road's flow runs on whichever thread is free first: queued behind the pose flow on
        # the worker, taken back here if the networks finish before the worker has begun it.
        road = None if tracking is None else geometry.track_road(grey) if tracking.cancel() else tracking.result()
        observation = None if observing is None else observing.result()
        if observation is not None and self.calibration_check is not None:
            self.calibration_check.add(self.frames, observation.flows, observation.gradient_prev)
        replacing = None
        if self._calibrating_on is not None and geometry is not None:
            replacing = self._calibrating_on.add(self.frames, None if observation is None else observation.flows,
                                                 None if observation is None else observation.gradient_prev,
                                                 None if observation is None else observation.gradient)
        t_pose = time.perf_counter()
        relative, network_relative, source, inliers, length_source = self._pose_step(net, geometry, observation, road)
        if self._warm_frames is not None:  # held back for the solve when the estimate settles
            frame = WarmUpFrame(self.frames, grey, net.depth.copy(), None if net.T is None else net.T.copy(),
                                None if relative is None else relative.copy())
            for i, T in self._warm_frames.add(frame):
                self._hand_out([i], T[None])
        t_fusion = time.perf_counter()
        depth = self._depth_step(net, observation, relative, source, native_hw)
        ms_fusion = 1000.0 * (time.perf_counter() - t_fusion)
        history = self._history
        if relative is None:
            pose, network_pose = np.eye(4), np.eye(4)
        else:
            pose, network_pose = history.poses[-1] @ relative, history.network_poses[-1] @ network_relative
        if not np.all(np.isfinite(pose)) or not np.all(np.isfinite(net.depth)):
            raise DataError(
                self.checkpoint, f"the network produced NaN or infinite values at frame {self.frames} (diverged weights?)"
            )
        ms = {
            **net.ms,
            "preprocess": net.ms["preprocess"] + 1000.0 * (t_net - t0),
            "geometry": 0.0 if observation is None else observation.ms,
            "road": 0.0 if road is None else road.ms,
            "scale": 1000.0 * (t_fusion - t_pose),
            "fusion": ms_fusion,
        }
        self._stretch_step(relative, refining)
        self._collect_refinement()  # its flow ran on the worker beside the depth stage
        ms["total"] = 1000.0 * (time.perf_counter() - t0)
        history.add(pose, network_pose, relative, source, length_source, ms)
        refined, self._closed = tuple(self._closed), []
        self.last = FrameResult(
            index=history.frames - 1,
            image=net.small,
            depth=(net.depth * np.float32(self.depth_scale)).astype(np.float32, copy=False),
            disp=net.disp,
            pose=pose,
            relative=relative,
            pose_vec=net.pose_vec,
            code=net.code,
            network_relative=network_relative,
            pose_source=source,
            inliers=inliers,
            length_source=length_source,
            depth_native=depth.depth,
            depth_source=depth.source,
            depth_coverage=depth.coverage,
            depth_factor=depth.scale,
            depth_scale_source=depth.scale_source,
            refined=refined,
        )
        if replacing is not None:
            self._replace_prior(replacing, grey, native_hw)
        return self.last

    # ------------------------------------------------------------------ keyframe refinement
    @staticmethod
    def _observe_keyframe(geometry: GeometricPose, refiner: KeyframeRefinement, grey: np.ndarray):
        small = geometry.shrink(grey)
        return refiner.observe(small, texture_gradient(small))

    def _stretch_step(self, relative: np.ndarray | None, refining) -> None:
        """Add this frame's online step to the stretch since the last keyframe; at a keyframe
        the stretch goes with the pair's measurement (collected at the end of the frame: the
        keyframe flow runs on the worker while this thread runs the depth stage)."""
        index = self._history.frames
        if relative is None:  # the stream's first frame
            self._end_stretch()
            self._closed.append((index, np.eye(4)))
            self._refined_poses.append(np.eye(4))
        elif self._refiner is None:  # no refinement (yet): the online step
            self._end_stretch()
            if self._warm_frames is None:  # else held back (_resolve_warm_up)
                self._hand_out([index], relative[None])
        else:
            self._stretch.append((index, relative.copy()))
        if refining is not None:
            if relative is None:  # the first keyframe: nothing to measure
                refining.result()
            else:
                self._refining, self._stretch = (refining, self._stretch), []

    def _collect_refinement(self) -> None:
        """The stretch in flight, refined (or kept), onto the steps handed out next."""
        if self._refining is None:
            return
        (future, stretch), self._refining = self._refining, None
        pair = future.result()
        steps = np.stack([T for _, T in stretch])
        if pair is not None and self._refiner is not None:
            steps, _ = self._refiner.close(steps, pair)
            self.refine_counts = dict(self._refiner.counts)
        self._hand_out([i for i, _ in stretch], steps)

    def _end_stretch(self) -> None:
        """Hand out what is pending (in flight: refined; the open stretch: as it is)."""
        if getattr(self, "_history", None) is None:
            return
        self._collect_refinement()
        if self._stretch:
            self._hand_out([i for i, _ in self._stretch], np.stack([T for _, T in self._stretch]))
            self._stretch = []

    def _hand_out(self, indices: list[int], steps: np.ndarray) -> None:
        for i, T in zip(indices, steps):
            self._closed.append((i, T))
            self._refined_poses.append(self._refined_poses[-1] @ T)
        if self.history is not None and len(self._refined_poses) > self.history:
            del self._refined_poses[: len(self._refined_poses) - self.history]

    def flush_refinement(self) -> tuple[tuple[int, np.ndarray], ...]:
        """The end of a stream: the refined steps not handed out yet (the last keyframe's
        stretch refined, the frames after it unrefined), as ``FrameResult.refined``."""
        self._end_stretch()
        self._release_warm_up()
        out, self._closed = tuple(self._closed), []
        return out

    @property
    def refined_trajectory(self) -> np.ndarray:
        """(M, 4, 4) the refined camera-to-world poses of the frames handed out so far
        (:attr:`FrameResult.refined`); M trails :attr:`frames` by the open stretch until
        :meth:`flush_refinement`. Equal to :attr:`trajectory` without the refinement."""
        return np.stack(self._refined_poses) if self._refined_poses else np.zeros((0, 4, 4))

    def _self_calibration_step(self, rgb: np.ndarray, native_hw: tuple[int, int]) -> np.ndarray | None:
        """The warm-up of a stream without intrinsics: the frame's flows collected; once the
        :class:`WarmUp` rule settles an estimate, it becomes the stream's intrinsics and the
        kept warm-up frames are solved again (:meth:`_resolve_warm_up`). Returns the frame's
        grey image where it made one."""
        if not (self.self_calibrate and self.pose_mode == "geometric" and self._K_native is None):
            return None
        if self._calibrating is None:
            self._calibrating = SelfCalibrationStage(native_hw, geometry=self.geometry_settings)
            self._warm_frames = WarmUpFrames() if self.refine else None
        grey = to_grey(rgb)
        cal = self._calibrating.offer(grey, self.warm_up)
        if cal is None:
            return grey
        self._calibrating, self.calibration = None, cal
        warm, self._warm_frames = self._warm_frames, None
        self.set_intrinsics(cal.K, native_hw, source=cal.estimate.source)
        est = cal.estimate
        if est.observed:
            log.info("intrinsics estimated from the first %d frames: fx = fy = %.1f, cx = %.1f, cy = %.1f (+-%.1f %%)",
                     cal.frames, cal.K[0, 0], cal.K[0, 2], cal.K[1, 2], 100 * est.sd_log_f)
        else:
            log.warning("%s after %d frames: the prior fx = %.1f (0.7 x width) from here on", est.reason, cal.frames, cal.K[0, 0])
        if warm is not None:
            self._resolve_warm_up(warm, native_hw)
        return grey

    def _resolve_warm_up(self, warm: WarmUpFrames, native_hw: tuple[int, int]) -> None:
        """The kept warm-up frames through the new geometric stage, in order: their steps go
        to the refined trajectory, and the stage goes on from the last of them."""
        geometry = self._geometric_stage(native_hw)
        t0 = time.perf_counter()
        sources: list[str] = []

        def solve(f: WarmUpFrame) -> np.ndarray | None:
            observation = geometry.observe(f.grey)
            road = geometry.track_road(f.grey)
            if observation is None or f.T is None:
                return None
            step = geometry.decide(observation, f.depth, f.T, road)
            sources.append(step.source)
            T = step.T_prev_new.copy()
            T[:3, 3] *= self.depth_scale
            return T

        steps, solved = warm.resolve(solve)
        if steps:
            self._hand_out([i for i, _ in steps], np.stack([T for _, T in steps]))
        seconds = time.perf_counter() - t0
        self.warm_up_resolved = {"frames": solved, "geometric": sources.count("geometric"), "seconds": round(seconds, 3)}
        log.info("the warm-up's last %d frames solved again with the intrinsics (%d geometric steps, %.1f s): "
                 "the refined trajectory has them", solved, sources.count("geometric"), seconds)

    def _replace_prior(self, cal: Calibration, grey: np.ndarray, native_hw: tuple[int, int]) -> None:
        """The estimate that settled during the run replaces the prior from the next frame on:
        the geometric stage starts again with it, primed with this frame, so the next step is
        geometric too; the trajectory goes on from this frame's pose (nothing jumps)."""
        self._calibrating_on, self.calibration = None, cal
        self.prior_replaced_at = self.frames
        fx_prior = float(self._K_native[0, 0])
        self.set_intrinsics(cal.K, native_hw, source="estimated")
        geometry = self._geometric_stage(native_hw)
        geometry.observe(grey)
        geometry.track_road(grey)
        log.warning("the focal length showed itself once the video turned: fx = fy = %.1f (+-%.1f %%) replaces the "
                    "prior %.1f from frame %d on", cal.K[0, 0], 100 * cal.estimate.sd_log_f, fx_prior, self.frames)

    def _release_warm_up(self) -> None:
        """A warm-up that ends without an estimate (the stream ends, or intrinsics are given):
        its held-back frames are handed out with their online steps."""
        warm, self._warm_frames = self._warm_frames, None
        if warm is not None and getattr(self, "_history", None) is not None:
            for i, T in warm.online():
                self._hand_out([i], T[None])

    def _undistort(self, rgb: np.ndarray, native_hw: tuple[int, int]) -> np.ndarray:
        """The frame through the pinhole camera (the maps are built once for the stream's size)."""
        if self._undistortion is None or self._undistortion[0] != native_hw:
            K = self.native_intrinsics
            try:
                check_distortion(K, self.distortion, native_hw)
            except ValueError as e:
                raise ArgumentError(f"lens distortion {self.distortion.tolist()}: {e}") from None
            self._undistortion = native_hw, undistortion_maps(K, self.distortion, native_hw)
        return undistort_image(rgb, self._undistortion[1])

    @property
    def intrinsics_source(self) -> str | None:
        """``given``, ``estimated`` or ``prior`` (the self-calibration's), None: none yet."""
        if self._K_native is None:
            return None
        return self._K_source

    def _depth_step(self, net: NetworkFrame, observation: TwoViewObservation | None, relative: np.ndarray | None,
                    source: str, native_hw: tuple[int, int]) -> DepthFrame:
        """The native-size depth of the new frame (step 6 of the module docstring)."""
        stage = self._depth_stage if self.uses_fusion else None
        if stage is None:
            t0 = time.perf_counter()
            depth = resize_depth(net.depth * np.float32(self.depth_scale), native_hw)
            return DepthFrame(depth, "learned", 0.0, self.depth_scale, "none", 1000.0 * (time.perf_counter() - t0))
        trusted = relative is not None and observation is not None and source in TRUSTED_STEPS
        return stage.process(net.depth, observation.flows if trusted else None, relative if trusted else None,
                             unscaled=self.depth_scale)

    def _check_stream(self, rgb: np.ndarray) -> tuple[int, int]:
        """The frame's native (h, w): the first frame of a stream sets it (and K's size where
        none was given); a later frame of another size is a DataError."""
        native_hw = rgb.shape[:2]
        if self._native_hw is None:
            self._native_hw = native_hw
            if self._K_native is not None and (self._K_net is None or self._K_hw is None):
                self._update_net_K(self._K_hw or native_hw)
            if self.pose_mode == "geometric" and self._K_native is None and not self._warned_no_K:
                log.info("geometric pose needs the camera intrinsics: without them every step is the network's")
                self._warned_no_K = True
        elif native_hw != self._native_hw:
            raise DataError(
                None,
                f"frame {self.frames} is {native_hw[1]}x{native_hw[0]} but the stream started at "
                f"{self._native_hw[1]}x{self._native_hw[0]}; call reset() to start a new stream",
            )
        return native_hw

    def _pose_step(
        self, net: NetworkFrame, geometry: GeometricPose | None, observation: TwoViewObservation | None,
        road: RoadTrack | None = None,
    ):
        """(relative, network_relative, source, inliers, length_source) of the new frame: the
        geometric stage's decision where it observed the pair, the network's pose otherwise;
        translations times ``depth_scale``. The first frame of a stream has no step."""
        if self.frames == 0:
            return None, None, "first", 0, "none"
        if net.T is None:
            raise RuntimeError("SequenceModel.step returned no pose for a frame with a predecessor")
        if observation is not None:
            step = geometry.decide(observation, net.depth, net.T, road)
            relative, source, inliers, length_source = step.T_prev_new.copy(), step.source, step.inliers, step.length_source
        else:
            relative, source, inliers = net.T.copy(), ("network" if self.pose_mode == "network" else "fallback:no_intrinsics"), 0
            length_source = "network"
        relative[:3, 3] *= self.depth_scale
        network_relative = net.T.copy()
        network_relative[:3, 3] *= self.depth_scale
        return relative, network_relative, source, inliers, length_source

    def __repr__(self) -> str:
        return (
            f"Odometry(checkpoint={self.checkpoint!r}, size={self.height}x{self.width}, device={self.device}, "
            f"frames={self.frames}, depth_scale={self.depth_scale:g})"
        )
