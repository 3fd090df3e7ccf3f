"""Online visual odometry with a trained savo model: one frame in, depth and pose out.

>>> vo = savo.Odometry.from_checkpoint("run/checkpoints/best.pt", device="cpu")
>>> for rgb in frames:                      # (H, W, 3) uint8 RGB at any resolution
...     depth, pose = vo.step(rgb)          # (h, w) float32, (4, 4) float64
>>> vo.trajectory                           # (N, 4, 4) camera-to-world, pose[0] = I

Per frame (:meth:`Odometry.step`):

1. the image is resized to the network size ``cfg.data.height x cfg.data.width`` exactly
   as the training data loader does (:func:`savo.data.augment.warp_image` with the
   identity augmentation: area interpolation when shrinking, bilinear when enlarging; no
   crop, so a different aspect ratio is stretched as it was in training);
2. the optical flow F(I_prev, I_new) is computed on the grey versions of the previous
   and the new *network-size* frames by the method and parameters the model was trained
   with (``cfg.data.flow_method``, :func:`savo.data.flow.flow_params_for`) and divided by (W, H) (zeros for the first frame,
   the convention of a stream without a predecessor); skipped when the model has no codes;
3. :meth:`savo.models.sequence_model.SequenceModel.step` runs the flow encoder, one
   CodeLSTM step (its state is carried between calls), DepthNet and the pose head of
   PoseMaskNet on (previous frame, new frame); no mask decoder, no discriminator;
4. with ``pose="geometric"`` (the default) and the intrinsics known, the step's pose comes
   from the geometric stage (:mod:`savo.infer.geometric_pose`): the essential matrix of a
   dense flow at a finer resolution gives the rotation and the direction, the new frame's
   predicted depth the length; it runs on a second thread beside the networks, and
   declines a pair it cannot trust (``fallback:REASON``: the network's pose is used).
   ``pose="network"`` is the paper's PoseMaskNet pose for every step;
5. the trajectory accumulates as ``pose[t] = pose[t-1] @ T_{t-1}_t`` (float64);
   :attr:`Odometry.network_trajectory` is the chain of the network's own steps (equal to
   :attr:`Odometry.trajectory` with ``pose="network"``).

Everything runs under ``torch.inference_mode()`` with the model in eval mode.

**Precision** (``precision``): ``fp32``; ``bf16`` (autocast to bfloat16 for the
convolutions, channels-last memory; depth, poses and the trajectory stay float32/64);
``auto`` (the default) picks bf16 on a CPU with AMX or AVX512-BF16 (where bf16 matrix
units make it about 1.6x faster, ``benchmarks/infer_speed.py``) and on a CUDA GPU that
supports it, fp32 elsewhere (the environment variable ``SAVO_PRECISION=fp32|bf16`` overrides
``auto``); :attr:`Odometry.precision` says what was chosen and why.

**Scale.** A monocular model recovers depth and translation only up to one unknown
global scale: the returned depth is the network's depth in [min_depth, max_depth] "metres"
of the training data, and translations are in the same units (view synthesis ties the two
together during training). Over a stream the scale may also drift. Give ``depth_scale``
(e.g. from a known camera height or a ground-truth median ratio) to multiply both the depth
and the translations; the rotations are scale-free.

**Intrinsics.** The networks take no camera intrinsics: depth and pose are predicted from
the images alone. K is needed by the geometric pose (step 4: without it every step is
``fallback:no_intrinsics``), to write calibrated outputs (``calib.txt`` of ``savo infer``)
and to back-project the depth into points; pass the intrinsics of the input images at
their native size as ``K`` and :attr:`Odometry.intrinsics` gives them at the network size
(:func:`savo.geometry.resize_intrinsics`).

Stage timings (ms per frame; :attr:`Odometry.timings`): ``preprocess`` (resize, grey,
tensor), ``flow`` (the optical flow; with ``overlap_flow``, its wall time on a second
thread beside DepthNet's encoder), ``encoder`` (FlowEncoder), ``depth`` (DepthNet; its
decoder only when the encoder overlapped the flow), ``pose``
(PoseMaskNet pose head), ``lstm`` (the rest of the model step: one CodeLSTM step and the
pose-vector-to-matrix glue), ``geometry`` (the geometric stage's flow and essential matrix,
on its own thread: wall time beside the networks; 0 with ``pose="network"``), ``scale``
(the geometric step's length from the depth and its checks), ``total``. Network stages are measured with forward hooks on the model's components; on
CUDA each boundary synchronises the device, so the stage times are the GPU's, not the
launch times.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import time
from collections import Counter, defaultdict, deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
import torch

from savo.checkpoint_io import load_model
from savo.data.augment import IDENTITY, plan_geometry, warp_image
from savo.data.flow import dense_flow, flow_params_for, normalise_flow, to_grey
from savo.errors import ArgumentError, DataError
from savo.geometry import resize_intrinsics
from savo.infer.geometric_pose import POSE_MODES, GeometricPose, GeometricPoseSettings
from savo.models.layers import fold_batchnorm as fold_batchnorm_layers
from savo.train.step import autocast_context
from savo.utils.precision import bf16_is_fast

log = logging.getLogger(__name__)

__all__ = [
    "Odometry", "FrameResult", "STAGES", "PRECISIONS", "Precision", "choose_precision", "POSE_MODES", "give_geometry_a_core",
]

#: Accepted ``precision`` values (the Literal type, and the tuple of its values).
Precision = Literal["auto", "fp32", "bf16"]
PRECISIONS: tuple[Precision, ...] = get_args(Precision)


def choose_precision(requested: Precision, device: torch.device) -> tuple[Literal["fp32", "bf16"], str]:
    """(``fp32`` or ``bf16``, the reason) for ``requested`` in :data:`PRECISIONS` on ``device``."""
    if requested not in PRECISIONS:
        raise ArgumentError(f"precision must be one of {', '.join(PRECISIONS)}, got {requested!r}")
    if requested != "auto":
        return requested, "requested"
    fast, why = bf16_is_fast(device)
    return ("bf16" if fast else "fp32"), f"auto: {why}"


@contextlib.contextmanager
def give_geometry_a_core(enabled: bool = True):
    """While the block runs, leave one CPU core to the geometric stage's thread: torch's
    intra-op threads one fewer than the cores (at least one) and OpenCV's pool one thread,
    so the networks and the geometry each keep a core instead of preempting each other.
    The thread counts are process-wide; they are put back when the block ends."""
    import os

    import cv2

    before = torch.get_num_threads(), cv2.getNumThreads()
    if enabled:
        torch.set_num_threads(max(1, (os.cpu_count() or 2) - 1))
        cv2.setNumThreads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before[0])
        cv2.setNumThreads(before[1])


#: Stage names of :attr:`Odometry.timings`, in pipeline order.
STAGES = ("preprocess", "flow", "encoder", "lstm", "depth", "pose", "geometry", "scale", "total")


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


def _to_uint8_rgb(image: Any) -> np.ndarray:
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


class _StageClock:
    """Per-frame ms of the model's components, measured by forward hooks."""

    _COMPONENTS = (("flow_encoder", "encoder"), ("depth_net", "depth"), ("pose_net", "pose"))

    def __init__(self, model: torch.nn.Module, device: torch.device):
        self.sync = device.type == "cuda"
        self.device = device
        self.ms: dict[str, float] = defaultdict(float)
        self._started: dict[str, float] = {}
        self.handles = []
        for attr, stage in self._COMPONENTS:
            module = getattr(model, attr, None)
            if isinstance(module, torch.nn.Module):
                self.handles.append(module.register_forward_pre_hook(self._pre(stage)))
                self.handles.append(module.register_forward_hook(self._post(stage)))

    def now(self) -> float:
        if self.sync:
            torch.cuda.synchronize(self.device)
        return time.perf_counter()

    def _pre(self, stage: str):
        def hook(module, args):
            self._started[stage] = self.now()

        return hook

    def _post(self, stage: str):
        def hook(module, args, output):
            self.ms[stage] += 1000.0 * (self.now() - self._started.pop(stage))

        return hook

    def take(self) -> dict[str, float]:
        out, self.ms = dict(self.ms), defaultdict(float)
        return out

    def close(self) -> None:
        for h in self.handles:
            h.remove()
        self.handles = []


class Odometry:
    """Streaming depth + visual odometry engine around a :class:`SequenceModel`.

    Args:
        model: a SequenceModel (put in eval mode and moved to ``device`` here).
        cfg: its Config (network size ``cfg.data.height x cfg.data.width``).
        device: torch device; None: the model's.
        K: (3, 3) intrinsics of the input frames at their native size, or None.
        K_image_hw: (h0, w0) size K belongs to; None: the size of the first frame.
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
    """

    def __init__(
        self,
        model: torch.nn.Module,
        cfg,
        *,
        device: str | torch.device | None = None,
        K: np.ndarray | None = None,
        K_image_hw: tuple[int, int] | None = None,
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
        self.lstm_window = lstm_window
        if not (np.isfinite(depth_scale) and depth_scale > 0):
            raise ArgumentError(f"depth_scale must be a positive number, got {depth_scale}")
        if device is None:
            param = next(model.parameters(), None)
            device = param.device if param is not None else "cpu"
        self.device = torch.device(device)
        self.precision, self.precision_reason = choose_precision(precision, self.device)
        self.model = model.to(self.device).eval()
        self.folded_batchnorms = fold_batchnorm_layers(self.model) if fold_batchnorm else 0
        if self.precision == "bf16":
            self.model = self.model.to(memory_format=torch.channels_last)
        self.cfg = cfg
        self.height, self.width = int(cfg.data.height), int(cfg.data.width)
        self.depth_scale = float(depth_scale)
        self.checkpoint = None if checkpoint is None else str(checkpoint)
        self.uses_flow = bool(getattr(model, "needs_flow", True))
        self.flow_params = flow_params_for(cfg.data.flow_method)
        # The flow (OpenCV, releases the GIL) runs on a second thread while DepthNet's
        # encoder, which needs no flow, runs here: on 2 cores the flow
        # costs no wall time.
        self.overlap_flow = (
            bool(overlap_flow)
            and self.uses_flow
            and hasattr(getattr(model, "depth_net", None), "encode")
        )
        self._pool = None
        self._geometry: GeometricPose | None = None
        self._warned_no_K = False
        self._K_native: np.ndarray | None = None
        self._K_hw: tuple[int, int] | None = None
        self._K_net: np.ndarray | None = None
        if K is not None:
            self.set_intrinsics(K, K_image_hw)
        self._clock = _StageClock(self.model, self.device)
        self.reset()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        device: str | torch.device = "cpu",
        *,
        K: np.ndarray | None = None,
        K_image_hw: tuple[int, int] | None = None,
        depth_scale: float = 1.0,
        lstm_window: int | None = None,
        precision: Precision = "auto",
        overlap_flow: bool = True,
        fold_batchnorm: bool = True,
        pose: str = "geometric",
        geometry: GeometricPoseSettings | None = None,
        camera_height: float | None = None,
        history: int | None = None,
    ) -> "Odometry":
        """Load a ``savo-checkpoint/1`` file (:func:`savo.checkpoint_io.load_model`).

        Raises SavoError naming the file when it is missing, corrupt or does not fit its config.
        """
        model, cfg = load_model(path, device)
        return cls(
            model, cfg, device=device, K=K, K_image_hw=K_image_hw, depth_scale=depth_scale,
            lstm_window=lstm_window, checkpoint=path, precision=precision, overlap_flow=overlap_flow,
            fold_batchnorm=fold_batchnorm, pose=pose, geometry=geometry,
            camera_height=camera_height, history=history,
        )

    def set_intrinsics(self, K: np.ndarray, image_hw: tuple[int, int] | None = None) -> None:
        """Intrinsics of the input frames (native size ``image_hw``; None: the first frame's)."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ArgumentError(f"intrinsics must be a finite 3x3 matrix with fx, fy > 0, got {K.tolist()}")
        self._K_native = K
        self._K_hw = None if image_hw is None else (int(image_hw[0]), int(image_hw[1]))
        self._K_net = None
        self._geometry = None
        if self._K_hw is not None:
            self._update_net_K(self._K_hw)

    def _update_net_K(self, native_hw: tuple[int, int]) -> None:
        self._K_hw = native_hw
        self._K_net = np.asarray(resize_intrinsics(self._K_native, native_hw, (self.height, self.width)), dtype=np.float64)

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Start a new stream: clears the LSTM state, the previous frame and the trajectory."""
        self._state = None
        self._prev_grey: np.ndarray | None = None
        keep = self.history
        self._frames = 0
        self._poses: deque[np.ndarray] = deque(maxlen=keep)
        self._relative: deque[np.ndarray] = deque(maxlen=keep)
        self._network_poses: deque[np.ndarray] = deque(maxlen=keep)
        self._sources: deque[str] = deque(maxlen=keep)
        self.source_counts: Counter[str] = Counter()  # pose sources of every step since reset
        self.length_counts: Counter[str] = Counter()  # length sources of every step since reset
        self.timings: dict[str, deque[float]] = {s: deque(maxlen=keep) for s in STAGES}
        self.last: FrameResult | None = None
        self._native_hw: tuple[int, int] | None = None
        if self._geometry is not None:
            self._geometry.reset()

    def close(self) -> None:
        """Remove the timing hooks from the model (only needed when the model is reused)
        and stop the flow thread."""
        self._clock.close()
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    @property
    def network_hw(self) -> tuple[int, int]:
        return self.height, self.width

    @property
    def intrinsics(self) -> np.ndarray | None:
        """(3, 3) K at the network size, or None (no K given, or its image size not yet known)."""
        return None if self._K_net is None else self._K_net.copy()

    @property
    def frames(self) -> int:
        """Frames processed since the last reset."""
        return self._frames

    @property
    def trajectory(self) -> np.ndarray:
        """(N, 4, 4) float64 camera-to-world poses of the frames so far (pose[0] = identity)."""
        return np.stack(list(self._poses)) if self._poses else np.zeros((0, 4, 4))

    @property
    def network_trajectory(self) -> np.ndarray:
        """(N, 4, 4) float64 the trajectory of the network's own steps (equal to
        :attr:`trajectory` with ``pose="network"``)."""
        return np.stack(list(self._network_poses)) if self._network_poses else np.zeros((0, 4, 4))

    @property
    def pose_sources(self) -> list[str]:
        """:attr:`FrameResult.pose_source` of every frame so far (``first`` for frame 0)."""
        return list(self._sources)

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
            self._geometry = GeometricPose(K, native_hw, self.geometry_settings, self.camera_height)
        return self._geometry

    @property
    def relative_poses(self) -> np.ndarray:
        """(N-1, 4, 4) float64 ``T_{t-1}_t`` of consecutive frames (translation times depth_scale)."""
        return np.stack(list(self._relative)) if self._relative else np.zeros((0, 4, 4))

    def median_timings(self, skip_first: int = 1) -> dict[str, float]:
        """Median ms per frame of each stage, leaving out the first ``skip_first`` frames (warm-up)."""
        out = {}
        for stage, kept in self.timings.items():
            values = list(kept)
            v = values[skip_first:] if len(values) > skip_first else values
            out[stage] = float(np.median(v)) if v else 0.0
        return out

    # ------------------------------------------------------------------ per frame
    def prepare(self, image: Any) -> np.ndarray:
        """Any accepted image -> (h, w, 3) uint8 RGB at the network size (the training resize)."""
        rgb = _to_uint8_rgb(image)
        native_hw = rgb.shape[:2]
        if native_hw == (self.height, self.width):
            return rgb
        # K only affects the plan's intrinsics, which are not used here.
        plan = plan_geometry(np.eye(3), native_hw, (self.height, self.width), IDENTITY)
        return warp_image(rgb, plan)

    def flow_tensor(self, prev_grey: np.ndarray | None, grey: np.ndarray) -> torch.Tensor | None:
        """(1, 2, h, w) normalised optical flow F(prev, new) on the device; None = zeros."""
        if prev_grey is None:
            return None
        flow = normalise_flow(dense_flow(prev_grey, grey, self.flow_params), self.width, self.height)
        return torch.from_numpy(np.ascontiguousarray(flow.transpose(2, 0, 1)))[None].to(self.device)

    def image_tensor(self, small: np.ndarray) -> torch.Tensor:
        """(h, w, 3) uint8 -> (1, 3, h, w) float32 in [0, 1] on the device (as the data loader)."""
        # A caller's read-only array (np.asarray of a PIL image) must not reach from_numpy,
        # which warns on those; the float conversion below copies anyway.
        small = small if small.flags.writeable else small.copy()
        t = torch.from_numpy(small).to(self.device).permute(2, 0, 1)[None].float().div_(255.0)
        return t.contiguous(memory_format=torch.channels_last) if self.precision == "bf16" else t

    def _autocast(self):
        # The trainer's autocast contexts: bf16 here is train.amp=bf16, fp32 is amp none.
        return autocast_context("bf16" if self.precision == "bf16" else "none", self.device)

    def step(self, image: Any) -> tuple[np.ndarray, np.ndarray]:
        """Process the next frame; returns (depth (h, w) float32, camera-to-world pose (4, 4) float64).

        ``image``: (H, W, 3) uint8 RGB numpy at any size (grey (H, W) is replicated), a
        float array in [0, 1], or a torch tensor (3, H, W) / (1, 3, H, W). Every frame of a
        stream must have the same native size (call :meth:`reset` between streams).
        The other outputs of this frame are in :attr:`last` (a :class:`FrameResult`).
        """
        result = self.process(image)
        return result.depth, result.pose

    def _worker(self):
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="savo-flow")
        return self._pool

    def process(self, image: Any) -> FrameResult:
        """:meth:`step`, returning the whole :class:`FrameResult`."""
        t0 = time.perf_counter()
        rgb = _to_uint8_rgb(image)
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
        geometry = self._geometric_stage(native_hw)
        # The geometric stage needs only the grey frames: it runs on the worker thread while
        # the networks run here (OpenCV and torch both release the GIL).
        observing = self._worker().submit(lambda: geometry.observe(to_grey(rgb))) if geometry is not None else None
        small = self.prepare(rgb)
        grey = to_grey(small) if self.uses_flow else None
        with torch.inference_mode():
            image_t = self.image_tensor(small)
            t1 = self._clock.now()
            features = None
            if self.overlap_flow and observing is None and self._prev_grey is not None:
                pending = self._worker().submit(self.flow_tensor, self._prev_grey, grey)
                with self._autocast():
                    features = self.model.depth_net.encode(image_t)
                flow_t = pending.result()
            else:
                flow_t = self.flow_tensor(self._prev_grey, grey) if self.uses_flow else None
            t2 = self._clock.now()
            self._clock.take()
            if self.lstm_window is not None and self._state is not None and self.frames % self.lstm_window == 0:
                self._state = dataclasses.replace(self._state, lstm=None)
            with self._autocast():
                extra = {} if features is None else {"image_features": features}
                out, self._state = self.model.step(image_t, flow_t, self._state, **extra)
            depth_net = out["depth"][0, 0].float().cpu().numpy()
            disp = out["disp"][0, 0].float().cpu().numpy()
            T = None if out["T"] is None else out["T"][0].double().cpu().numpy()
            pose_vec = None if out["pose_vec"] is None else out["pose_vec"][0].float().cpu().numpy()
            code = out.get("refined_code")
            code = None if code is None else code[0].float().cpu().numpy()
            t3 = self._clock.now()
            stage_ms = self._clock.take()
        observation = None if observing is None else observing.result()
        t4 = time.perf_counter()

        network_relative = None
        source, inliers, length_source = "first", 0, "none"
        if self._frames == 0:
            pose, relative = np.eye(4), None
            self._network_poses.append(np.eye(4))
        else:
            if T is None:
                raise RuntimeError("SequenceModel.step returned no pose for a frame with a predecessor")
            if observation is not None:
                step = geometry.decide(observation, depth_net, T)
                relative, source, inliers = step.T_prev_new.copy(), step.source, step.inliers
                length_source = step.length_source
            else:
                relative, source = T.copy(), ("network" if self.pose_mode == "network" else "fallback:no_intrinsics")
                length_source = "network"
            relative[:3, 3] *= self.depth_scale
            network_relative = T.copy()
            network_relative[:3, 3] *= self.depth_scale
            pose = self._poses[-1] @ relative
            self._relative.append(relative)
            self._network_poses.append(self._network_poses[-1] @ network_relative)
        if not np.all(np.isfinite(pose)) or not np.all(np.isfinite(depth_net)):
            raise DataError(
                self.checkpoint, f"the network produced NaN or infinite values at frame {self.frames} (diverged weights?)"
            )
        self._poses.append(pose)
        self._sources.append(source)
        self._frames += 1
        if relative is not None:
            self.source_counts[source] += 1
            self.length_counts[length_source] += 1
        self._prev_grey = grey

        net_ms = 1000.0 * (t3 - t2)
        named = {k: stage_ms.get(k, 0.0) for k in ("encoder", "depth", "pose")}
        times = {
            "preprocess": 1000.0 * (t1 - t0),
            "flow": 1000.0 * (t2 - t1),
            **named,
            "lstm": max(0.0, net_ms - sum(named.values())),
            "geometry": 0.0 if observation is None else observation.ms,
            "scale": 1000.0 * (time.perf_counter() - t4),
            "total": 1000.0 * (time.perf_counter() - t0),
        }
        for k in STAGES:
            self.timings[k].append(times[k])
        self.last = FrameResult(
            index=self._frames - 1,
            image=small,
            depth=(depth_net * np.float32(self.depth_scale)).astype(np.float32, copy=False),
            disp=disp,
            pose=pose,
            relative=relative,
            pose_vec=pose_vec,
            code=code,
            network_relative=network_relative,
            pose_source=source,
            inliers=inliers,
            length_source=length_source,
        )
        return self.last

    def __repr__(self) -> str:
        return (
            f"Odometry(checkpoint={self.checkpoint!r}, size={self.height}x{self.width}, device={self.device}, "
            f"frames={self.frames}, depth_scale={self.depth_scale:g})"
        )
