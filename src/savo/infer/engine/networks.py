"""The paper's networks on one frame of a stream: the training resize, the optical flow of
the previous and the new network-size frames, and one step of the SequenceModel.

Per frame (:meth:`NetworkStage.run`):

1. the image is resized to the network size ``cfg.data.height x cfg.data.width`` exactly
   as the training data loader does (:func:`savo.data.augment.warp_image` with the
   identity augmentation: area interpolation when shrinking, bilinear when enlarging; no
   crop, so a different aspect ratio is stretched as it was in training);
2. the optical flow F(I_prev, I_new) is computed on the grey versions of the previous and
   the new *network-size* frames by the method and parameters the model was trained with
   (``cfg.data.flow_method``, :func:`savo.data.flow.flow_params_for`) and divided by
   (W, H) (zeros for the first frame, the convention of a stream without a predecessor);
   skipped when the model has no codes. With ``overlap_flow`` and the worker thread free,
   the flow runs there while DepthNet's encoder, which needs no flow, runs here;
3. :meth:`savo.models.sequence_model.SequenceModel.step` runs the flow encoder, one
   CodeLSTM step (its state is carried between calls), DepthNet and the pose head of
   PoseMaskNet on (previous frame, new frame); no mask decoder, no discriminator.

Everything runs under ``torch.inference_mode()`` with the model in eval mode, at the
precision of :mod:`savo.infer.engine.precision` (bf16: autocast for the convolutions,
channels-last memory; depth and poses come out float32/64).
"""

from __future__ import annotations

import dataclasses
import time
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
import torch

from savo.data.augment import IDENTITY, plan_geometry, warp_image
from savo.data.flow import dense_flow, flow_params_for, normalise_flow, to_grey
from savo.infer.engine.precision import Precision, choose_precision
from savo.infer.engine.threads import Worker
from savo.models.layers import fold_batchnorm as fold_batchnorm_layers
from savo.train.step import autocast_context

__all__ = ["NetworkStage", "NetworkFrame", "StageClock"]


class StageClock:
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

@dataclass
class NetworkFrame:
    """The networks' outputs for one frame (numpy, on the CPU).

    Attributes:
        small: (h, w, 3) uint8 RGB, the frame at network size.
        depth: (h, w) float32 network depth.
        disp: (h, w) float32 network disparity ``1 / depth``.
        T: (4, 4) float64 PoseMaskNet's ``T_{t-1}_t`` (network units), None for the first frame.
        pose_vec: (6,) float32 raw ``[rx, ry, rz, tx, ty, tz]``, None for the first frame.
        code: (D,) float32 refined code c'_t, None without codes.
        ms: ms of ``preprocess``, ``flow``, ``encoder``, ``depth``, ``pose``, ``lstm``.
    """

    small: np.ndarray
    depth: np.ndarray
    disp: np.ndarray
    T: np.ndarray | None
    pose_vec: np.ndarray | None
    code: np.ndarray | None
    ms: dict[str, float]


class NetworkStage:
    """The model of one engine and the state it carries along a stream (the CodeLSTM state,
    the previous network-size grey frame).

    Args:
        model: a SequenceModel (put in eval mode and moved to ``device`` here).
        cfg: its Config (network size ``cfg.data.height x cfg.data.width``).
        device: torch device.
        precision: ``auto`` | ``fp32`` | ``bf16`` (:func:`savo.infer.engine.precision.choose_precision`).
        overlap_flow: run the flow on the worker thread beside DepthNet's encoder.
        fold_batchnorm: fold the model's BatchNorm layers into the convolutions before them
            (in place: :func:`savo.models.layers.fold_batchnorm`).
        lstm_window: None: the CodeLSTM state is carried over the whole stream; N: reset to
            zeros every N frames.
    """

    def __init__(self, model: torch.nn.Module, cfg, device: torch.device, *, precision: Precision = "auto",
                 overlap_flow: bool = True, fold_batchnorm: bool = False, lstm_window: int | None = None):
        self.device = device
        self.precision, self.precision_reason = choose_precision(precision, self.device)
        self.model = model.to(self.device).eval()
        self.folded_batchnorms = fold_batchnorm_layers(self.model) if fold_batchnorm else 0
        if self.precision == "bf16":
            self.model = self.model.to(memory_format=torch.channels_last)
        self.cfg = cfg
        self.height, self.width = int(cfg.data.height), int(cfg.data.width)
        self.lstm_window = lstm_window
        self.uses_flow = bool(getattr(model, "needs_flow", True))
        self.flow_params = flow_params_for(cfg.data.flow_method)
        # The flow (OpenCV, releases the GIL) runs on a second thread while DepthNet's
        # encoder, which needs no flow, runs here: on 2 cores the flow costs no wall time.
        self.overlap_flow = (
            bool(overlap_flow)
            and self.uses_flow
            and hasattr(getattr(model, "depth_net", None), "encode")
        )
        self.clock = StageClock(self.model, self.device)
        self.reset()

    def reset(self) -> None:
        """A new stream: no LSTM state, no previous frame."""
        self._state = None
        self._prev_grey: np.ndarray | None = None

    def close(self) -> None:
        self.clock.close()

    def prepare(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB -> (h, w, 3) uint8 RGB at the network size (the training resize)."""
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

    def autocast(self):
        # The trainer's autocast contexts: bf16 here is train.amp=bf16, fp32 is amp none.
        return autocast_context("bf16" if self.precision == "bf16" else "none", self.device)

    def run(self, rgb: np.ndarray, frame_index: int, worker: Worker | None) -> NetworkFrame:
        """The networks on the stream's next frame ``rgb`` ((H, W, 3) uint8); ``frame_index``
        counts the frames since the last reset; ``worker``: the free worker thread for the
        overlapped flow, or None (it is busy: the flow runs here)."""
        t0 = time.perf_counter()
        small = self.prepare(rgb)
        grey = to_grey(small) if self.uses_flow else None
        with torch.inference_mode():
            image_t = self.image_tensor(small)
            t1 = self.clock.now()
            features = None
            if self.overlap_flow and worker is not None and self._prev_grey is not None:
                pending = worker.submit(self.flow_tensor, self._prev_grey, grey)
                with self.autocast():
                    features = self.model.depth_net.encode(image_t)
                flow_t = pending.result()
            else:
                flow_t = self.flow_tensor(self._prev_grey, grey) if self.uses_flow else None
            t2 = self.clock.now()
            self.clock.take()
            if self.lstm_window is not None and self._state is not None and frame_index % self.lstm_window == 0:
                self._state = dataclasses.replace(self._state, lstm=None)
            with self.autocast():
                extra = {} if features is None else {"image_features": features}
                out, self._state = self.model.step(image_t, flow_t, self._state, **extra)
            depth = out["depth"][0, 0].float().cpu().numpy()
            disp = out["disp"][0, 0].float().cpu().numpy()
            T = None if out["T"] is None else out["T"][0].double().cpu().numpy()
            pose_vec = None if out["pose_vec"] is None else out["pose_vec"][0].float().cpu().numpy()
            code = out.get("refined_code")
            code = None if code is None else code[0].float().cpu().numpy()
            t3 = self.clock.now()
            stage_ms = self.clock.take()
        self._prev_grey = grey
        named = {k: stage_ms.get(k, 0.0) for k in ("encoder", "depth", "pose")}
        ms = {
            "preprocess": 1000.0 * (t1 - t0),
            "flow": 1000.0 * (t2 - t1),
            **named,
            "lstm": max(0.0, 1000.0 * (t3 - t2) - sum(named.values())),
        }
        return NetworkFrame(small, depth, disp, T, pose_vec, code, ms)
