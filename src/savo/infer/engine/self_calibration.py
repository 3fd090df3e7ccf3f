"""The self-calibration stage: the camera's intrinsics from the stream itself, for a video
that comes without them (:mod:`savo.geometry.self_calibration` holds the method).

Per frame, :meth:`SelfCalibrationStage.add` does what the geometric stage does first (the
grey frame at its geometry resolution, OpenCV DIS ``medium`` flows forward and backward of the
pair, the Sobel gradient) and keeps only the last window's flows: every ``stride`` frames the
window that ends there becomes tracks (:func:`savo.geometry.self_calibration.chain_tracks`),
so memory stays bounded however long the warm-up. :meth:`SelfCalibrationStage.estimate`
fits the windows collected so far and answers at the native size.

**Warm-up** (:func:`calibrate_frames`, used by ``savo calibrate`` and by ``savo infer``
before its run when no intrinsics are given and the input can be read twice): frames are
added until the estimate is observed with its standard deviation at most
``target_sd`` (tried every ``check_every`` frames from ``min_frames`` on) or ``max_frames``
are read; the run then uses the estimate (or the stated prior, when the motion never showed
the focal length) for every frame from the first. An estimate never changes midway; a prior
is replaced once, by the first estimate that the run's own turns settle
(:class:`StreamCalibration`, from the geometric stage's flows), and the trajectory goes on
from the frame where it happens (no jump).
"""

from __future__ import annotations

import logging
import time
from collections import deque
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from savo.geometry import resize_intrinsics
from savo.geometry.lens import edge_displacement_px
from savo.geometry.self_calibration import (
    IntrinsicsEstimate,
    SelfCalibrationSettings,
    TrackWindow,
    estimate_from_windows,
    may_observe_focal,
    prior_intrinsics,
    window_both_ways,
)
from savo.infer.engine.geometric_pose import GeometricPoseSettings, geometry_hw, pair_flows, texture_gradient
from savo.infer.engine.known_flows import KnownFlows
from savo.infer.engine.road_scale import dis_flow
from savo.infer.engine.threads import Worker

__all__ = ["TrackWindows", "SelfCalibrationStage", "StreamCalibration", "Calibration", "WarmUp", "calibrate_frames", "intrinsics_record"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Calibration:
    """The answer of the stage at the native size.

    Attributes:
        K: (3, 3) float64 intrinsics of the native frames (the prior where not observed).
        estimate: the estimate at the geometry resolution (source, reason, windows, per-window fits).
        frames: frames read.
        ms_per_frame: wall time of the stage per frame read (flows, tracks and the fits).
        native_hw: (h, w) of the frames read.
    """

    K: np.ndarray
    estimate: IntrinsicsEstimate
    frames: int
    ms_per_frame: float
    native_hw: tuple[int, int] = (0, 0)


class TrackWindows:
    """A stream's windows of tracks from its consecutive pairs' flows: every ``stride`` frames
    the last ``window`` frames' flows chained, forward from the window's first frame and, with
    ``reverse``, back from its last (:func:`~savo.geometry.self_calibration.window_both_ways`,
    as :func:`~savo.geometry.self_calibration.window_tracks` does); only that many pairs' flows
    are kept. Used by the warm-up (:class:`SelfCalibrationStage`), the running estimate
    (:class:`StreamCalibration`) and the calibration check
    (:class:`~savo.infer.engine.calibration_check.CalibrationCheck`, forward only).

    Args:
        settings: the windows' (``window``, ``stride`` and the tracks' thresholds).
        reverse: also the windows tracked back from their last frame.
    """

    def __init__(self, settings: SelfCalibrationSettings, reverse: bool = True):
        self.settings = settings
        self.reverse = bool(reverse)
        span = settings.window - 1
        self._flows: deque = deque(maxlen=span)  # (forward, backward) of the last pairs
        self._gradients: deque = deque(maxlen=span)  # of each pair's first frame
        self._first: int | None = None  # frame index of the oldest pair's first frame

    def __len__(self) -> int:
        return len(self._flows)

    def add(self, frame: int, flows: tuple[np.ndarray, np.ndarray] | None,
            gradient_prev: np.ndarray | None, gradient: np.ndarray | None = None) -> list[TrackWindow]:
        """The pair (``frame - 1``, ``frame``)'s flows and its frames' gradients (flows or
        ``gradient_prev`` None: the pair has none, and the tracks start again after it;
        ``gradient`` None: no reverse window ends at this pair); the windows this pair
        completes whose tracks hold (none, the forward one, the reverse one or both)."""
        if flows is None or gradient_prev is None:
            self._flows.clear()
            self._gradients.clear()
            return []
        if not self._flows:
            self._first = frame - 1
        elif len(self._flows) == self._flows.maxlen:
            self._first += 1
        self._flows.append(flows)
        self._gradients.append(gradient_prev)
        if len(self._flows) < self._flows.maxlen or self._first % self.settings.stride:
            return []
        return window_both_ways([f for f, _ in self._flows], [b for _, b in self._flows], self._first,
                                self._gradients[0], gradient, self.settings,
                                reverse=self.reverse and gradient is not None)


def _native_square(K: np.ndarray, hw: tuple[int, int], native_hw: tuple[int, int]) -> np.ndarray:
    """An estimate's K at the native size, square pixels (the geometry size's rounding differs
    between the axes)."""
    K = np.asarray(resize_intrinsics(K, hw, native_hw), dtype=np.float64)
    K[1, 1] = K[0, 0]
    return K


class SelfCalibrationStage:
    """Collects a stream's windows of tracks and estimates its intrinsics.

    Args:
        native_hw: (h, w) of the native frames.
        settings: the estimate's (:class:`SelfCalibrationSettings`).
        geometry: the geometric stage's settings (its resolution and DIS preset).
        known_flows: where the pairs' flows are kept for the run that follows over the same
            frames (its geometric stage's, the same arrays); not used where ``geometry``'s
            pair flows are not the preset's (:attr:`GeometricPoseSettings.preset_flow`).
        worker: a second thread (:class:`~savo.infer.engine.threads.Worker`, the caller's to
            close) for each pair's backward flow while this one computes the forward: where
            nothing else runs beside the stage (``savo infer``'s warm-up before its run, whose
            OpenCV has one thread), the second core is otherwise idle.
    """

    def __init__(
        self,
        native_hw: tuple[int, int],
        settings: SelfCalibrationSettings | None = None,
        geometry: GeometricPoseSettings | None = None,
        known_flows: KnownFlows | None = None,
        worker: Worker | None = None,
    ):
        self.settings = settings or SelfCalibrationSettings()
        self.geometry = geometry or GeometricPoseSettings()
        self.native_hw = (int(native_hw[0]), int(native_hw[1]))
        self.hw = geometry_hw(self.native_hw, self.geometry)
        # The preset's own flows: the windows' tracks were measured on them (finer ones gave
        # worse focal lengths: docs/experiments/real_video.md, "The pair flows down to the finest level").
        self._forward, self._backward = dis_flow(self.geometry.flow_preset), dis_flow(self.geometry.flow_preset)
        # Handed on only where they are the geometric stage's own.
        self.known_flows = known_flows if self.geometry.preset_flow else None
        self._windows = TrackWindows(self.settings)
        self._worker = worker
        self._prev: np.ndarray | None = None  # the last frame at the geometry resolution, and its gradient
        self._prev_gradient: np.ndarray | None = None
        self.windows: list[TrackWindow] = []
        self._fits: dict = {}  # the windows' turn tests and fits, kept between estimates (estimate_from_windows)
        self.last: Calibration | None = None  # the last estimate :meth:`offer` tried
        self.frames = 0
        self.seconds = 0.0

    def add(self, grey_native: np.ndarray) -> None:
        """One more frame ((h0, w0) uint8 grey at the native size)."""
        import cv2

        t0 = time.perf_counter()
        grey = np.asarray(grey_native)
        if grey.shape != self.native_hw:
            raise ValueError(f"frame {self.frames} is {grey.shape}, the stream's frames are {self.native_hw}")
        h, w = self.hw
        small = grey if grey.shape == (h, w) else cv2.resize(grey, (w, h), interpolation=cv2.INTER_AREA)
        gradient = texture_gradient(small)
        if self._prev is not None:
            # From zero, not from the last pair's as the geometric stage's: on the ray-cast hall
            # the windows' focal length is worse on those (docs/experiments/real_video.md, "The
            # pair flows started from the last pair's").
            flows = pair_flows(self._forward, self._backward, self._prev, small, None, self._worker)
            if self.known_flows is not None:
                self.known_flows.put(self._prev, small, flows)
            self.windows.extend(self._windows.add(self.frames, flows, self._prev_gradient, gradient))
        self._prev, self._prev_gradient = small, gradient
        self.frames += 1
        self.seconds += time.perf_counter() - t0

    def estimate(self) -> Calibration:
        """The intrinsics from the windows so far, at the native size."""
        t0 = time.perf_counter()
        est = estimate_from_windows(self.windows, self.hw, self.settings, cache=self._fits)
        self.seconds += time.perf_counter() - t0
        return Calibration(_native_square(est.K, self.hw, self.native_hw), est, self.frames, 1000.0 * self.seconds / max(1, self.frames), self.native_hw)

    def offer(self, grey_native: np.ndarray, warm_up: "WarmUp") -> Calibration | None:
        """:meth:`add` the next frame; the calibration once ``warm_up`` settles one, else None
        (the last estimate tried is :attr:`last`)."""
        self.add(grey_native)
        if not warm_up.due(self.frames):
            return None
        self.last = self.estimate()
        return self.last if warm_up.settled(self.last) else None


@dataclass(frozen=True)
class WarmUp:
    """When the warm-up asks for an estimate and when it accepts one.

    Attributes:
        max_frames: frames read at most; then the estimate (or the prior) is taken as it is.
        min_frames: the first estimate after this many frames (4 windows of 12 every 4).
        check_every: the next ones every this many frames.
        target_sd: an observed estimate with a deviation of log f at most this ends it.
    """

    max_frames: int = 300
    min_frames: int = 48
    check_every: int = 48
    target_sd: float = 0.01

    def due(self, frames: int) -> bool:
        """An estimate is due after ``frames`` frames."""
        return frames >= self.max_frames or (frames >= self.min_frames and (frames - self.min_frames) % self.check_every == 0)

    def settled(self, calibration: Calibration) -> bool:
        """The warm-up ends with ``calibration``."""
        est = calibration.estimate
        return calibration.frames >= self.max_frames or (est.observed and est.sd_log_f <= self.target_sd)


class StreamCalibration:
    """The prior's focal length replaced as the turns come: where the warm-up ended with the
    prior (the motion did not show the focal length), the running stream goes on collecting
    windows from the geometric stage's own flows (:attr:`TwoViewObservation.flows`, the
    geometry resolution: no flow of its own) and estimates again with each new window that
    turns (its fit alone is new: the others' are cached); :meth:`add` returns the
    calibration once an estimate is observed with a deviation of log f at most ``max_sd``, and the engine takes it from the next frame on
    (:meth:`savo.infer.engine.odometry.Odometry.process`). Only windows that turn are kept
    (at most ``max_windows``), so a straight drive of any length costs their chaining alone.

    Args:
        geometry_hw: (h, w) of the geometry resolution.
        native_hw: (h, w) of the native frames.
        settings: the estimate's (:class:`SelfCalibrationSettings`).
        max_sd: an observed estimate with a deviation of log f at most this replaces the
            prior (2 %: looser than the warm-up's 1 %, since the prior it replaces may be 20 %
            off; seq 07's second turn alone gives 1.1 %).
        max_windows: turning windows kept at most (the oldest go first).
    """

    def __init__(self, geometry_hw: tuple[int, int], native_hw: tuple[int, int],
                 settings: SelfCalibrationSettings | None = None, max_sd: float = 0.02, max_windows: int = 100):
        self.settings = settings or SelfCalibrationSettings()
        self.max_sd = float(max_sd)
        self.hw = (int(geometry_hw[0]), int(geometry_hw[1]))
        self.native_hw = (int(native_hw[0]), int(native_hw[1]))
        self.max_windows = int(max_windows)
        self._windows = TrackWindows(self.settings)
        self._K0 = prior_intrinsics(self.hw, self.settings.prior_fx_ratio)
        self.windows: list[TrackWindow] = []
        self._fits: dict = {}
        self.pairs = 0
        self.seconds = 0.0
        self.last: IntrinsicsEstimate | None = None

    def add(self, frame: int, flows: tuple[np.ndarray, np.ndarray] | None, gradient_prev: np.ndarray | None,
            gradient: np.ndarray | None = None) -> Calibration | None:
        """The pair (``frame - 1``, ``frame``)'s flows and its frames' gradients (flows or
        ``gradient_prev`` None: the pair has none, and the tracks start again after it;
        :meth:`TrackWindows.add`); the calibration where an estimate settles with this pair,
        else None."""
        if flows is None or gradient_prev is None:
            self._windows.add(frame, None, None)
            return None
        t0 = time.perf_counter()
        self.pairs += 1
        st = self.settings
        # A window kept turns by min_rotation_deg by the pure rotation of its rays (the
        # warm-up's test takes half that): the running stream pays for the fits, on its
        # own thread, so gentle curves that never observe f are not fitted (06: 8 of its 10 windows).
        new = [w for w in self._windows.add(frame, flows, gradient_prev, gradient)
               if may_observe_focal(w.tracks, self._K0, st, share=1.0)]
        found = None
        if new:
            self.windows.extend(new)
            dropped = {(w.first_frame, w.reverse) for w in self.windows[: max(0, len(self.windows) - self.max_windows)]}
            if dropped:  # their cached fits go with them: memory stays bounded over an endless stream
                del self.windows[: len(dropped)]
                for key in [k for k in self._fits if k[1] in dropped]:
                    del self._fits[key]
            # Estimated again with each new turning window (the others' fits are cached).
            est = self.last = estimate_from_windows(self.windows, self.hw, st, cache=self._fits)
            if est.observed and est.sd_log_f <= self.max_sd:
                found = est
        self.seconds += time.perf_counter() - t0
        if found is None:
            return None
        return Calibration(_native_square(found.K, self.hw, self.native_hw), found, self.pairs,
                           1000.0 * self.seconds / self.pairs, self.native_hw)


def calibrate_frames(
    greys: Iterable[np.ndarray],
    *,
    settings: SelfCalibrationSettings | None = None,
    geometry: GeometricPoseSettings | None = None,
    max_frames: int = 300,
    min_frames: int = 48,
    check_every: int = 48,
    target_sd: float = 0.01,
    known_flows: KnownFlows | None = None,
) -> Calibration:
    """The warm-up: grey native frames added until the estimate is observed with a standard
    deviation of log f at most ``target_sd`` (tried every ``check_every`` frames from
    ``min_frames`` on) or ``max_frames`` are read (or the frames end). ``known_flows``: the
    pairs' flows are kept there for the run that follows (:mod:`savo.infer.engine.known_flows`).

    Raises:
        ValueError: no frame at all.
    """
    rule = WarmUp(max_frames, min_frames, check_every, target_sd)
    stage: SelfCalibrationStage | None = None
    worker = Worker()  # the backward flows (nothing else runs beside the warm-up)
    try:
        for grey in greys:
            if stage is None:
                stage = SelfCalibrationStage(np.shape(grey)[:2], settings, geometry, known_flows, worker)
            settled = stage.offer(grey, rule)
            if settled is not None:
                return settled
        if stage is None:
            raise ValueError("no frame to calibrate from")
        if stage.last is not None and stage.last.frames == stage.frames:
            return stage.last
        return stage.estimate()
    finally:
        worker.close()


def intrinsics_record(
    K: np.ndarray, source: str, calibration: Calibration | None = None, *, distortion=None, image_hw=None
) -> dict:
    """summary.json's ``intrinsics``: ``{fx, fy, cx, cy, source, ...}`` at the native size;
    ``source``: ``given``, ``estimated`` or ``prior``; with a calibration, how many frames it
    read and how many its observing windows span, its confidence, standard deviation of log
    f, principal point, lens distortion and, for the prior, the reason. With the given lens
    ``distortion`` coefficients (frames of ``image_hw`` undistorted): them, and how far the
    lens moves the image's edges (px)."""
    K = np.asarray(K, dtype=np.float64)
    rec = {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2]), "source": source}
    if distortion is not None:
        rec.update(
            distortion_coefficients=[float(v) for v in np.asarray(distortion).reshape(-1)],
            distortion_edge_px=round(edge_displacement_px(K, distortion, image_hw), 2),
            undistorted=True,
        )
    if calibration is not None:
        est = calibration.estimate
        rec.update(
            frames_read=calibration.frames,
            frames_observing=est.frames,
            windows=est.windows,
            windows_tried=est.windows_tried,
            confidence=round(est.confidence, 4),
            sd_log_f=None if not np.isfinite(est.sd_log_f) else round(est.sd_log_f, 5),
            principal_point=est.principal_point,
            distortion=est.distortion,
            distortion_k1=round(est.distortion_k1, 5),
            reason=est.reason or None,
            ms_per_frame=round(calibration.ms_per_frame, 2),
        )
    return rec
