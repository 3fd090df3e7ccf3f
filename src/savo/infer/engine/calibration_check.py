"""The calibration check: while a stream runs with known intrinsics (given, estimated by the
warm-up, or the prior), the focal length its motion shows is compared with the one in use.

The geometric stage's own flows (:attr:`TwoViewObservation.flows`, the geometry resolution)
are chained into a window of tracks every ``stride`` frames
(:class:`savo.infer.engine.self_calibration.TrackWindows`); a window that turns is fitted with the
focal length free and the principal point held at the one in use
(:func:`savo.geometry.self_calibration.calibrate_window`), on a thread of its own (the tracks
are chained on the stream's thread, a few ms a window, so that no flow is kept; a window
that finds :attr:`CalibrationCheck.MAX_PENDING` windows waiting is skipped and counted). Where the last observing windows agree on a focal length more
than 10 % from the reference (:func:`savo.geometry.self_calibration.focal_change`), that is
an event, logged as a warning and kept in :attr:`CalibrationCheck.events`:

- ``disagrees``: the first event of given intrinsics: the calibration is not this video's
  (another camera, another image size, a crop);
- ``changed``: a later event, or any event of an estimate or a prior: the focal length of
  the video changed (a zoom), or a prior met its first turns. The reference becomes the new
  focal length (a zoom back is another event).

The intrinsics in use are not changed: the trajectory keeps one camera (what a changed
calibration did to it is for the user to judge from the events' frames), and no estimate is
averaged over a zoom.
"""

from __future__ import annotations

import logging
import math
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass

import numpy as np

from savo.geometry.self_calibration import (
    SelfCalibrationSettings,
    WindowCalibration,
    calibrate_window,
    focal_change,
    may_observe_focal,
    observing_windows,
)
from savo.infer.engine.self_calibration import TrackWindows

__all__ = ["CalibrationCheck", "FocalEvent"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FocalEvent:
    """A focal length of the video that differs from the reference (native pixels).

    Attributes:
        kind: ``disagrees`` (given intrinsics) or ``changed`` (a zoom, or a prior's first turns).
        frame: the first frame of the first window that showed it.
        fx_reference: the focal length it differs from (the one in use, or the last event's).
        fx_video: the focal length the windows show.
        windows: observing windows it rests on.
    """

    kind: str
    frame: int
    fx_reference: float
    fx_video: float
    windows: int


class CalibrationCheck:
    """Compares the focal length a stream shows with the one in use.

    Args:
        K: (3, 3) intrinsics in use at the geometry resolution (the geometric stage's).
        hw: (h, w) of the geometry resolution.
        native_scale: native pixels per geometry pixel (for the reports).
        source: ``given``, ``estimated`` or ``prior``: the kind of the first event.
        settings: the windows' settings (:class:`SelfCalibrationSettings`); ``stride`` is
            :attr:`STRIDE` unless given: the check does not need every window.
    """

    #: A window spans and starts every this many frames (non-overlapping windows: the check
    #: needs a few windows soon after a change, not the warm-up's longest ones).
    STRIDE = 12
    #: Observing windows that must agree on a change.
    AGREE = 3
    #: Windows waiting for their fit at most (more: the window is skipped and counted).
    MAX_PENDING = 8

    def __init__(self, K: np.ndarray, hw: tuple[int, int], native_scale: float = 1.0, source: str = "given",
                 settings: SelfCalibrationSettings | None = None):
        self.K = np.asarray(K, dtype=np.float64).copy()
        self.hw = (int(hw[0]), int(hw[1]))
        self.native_scale = float(native_scale)
        self.source = source
        self.settings = settings or SelfCalibrationSettings(window=self.STRIDE, stride=self.STRIDE, max_tracks=150)
        # Forward windows only: its thresholds (AGREE windows in a row) were set on them.
        self._windows = TrackWindows(self.settings, reverse=False)
        self._reference = float(self.K[0, 0])
        self._since = 0  # windows before this index are before the last event
        self.fits: list[WindowCalibration] = []
        self.events: list[FocalEvent] = []
        self.windows_tried = self.windows_skipped = 0
        self.seconds = 0.0
        self._pool: ThreadPoolExecutor | None = None
        self._pending: list[Future] = []

    def add(self, frame: int, flows: tuple[np.ndarray, np.ndarray] | None, gradient_prev: np.ndarray | None) -> None:
        """The pair (``frame - 1``, ``frame``)'s flows and its first frame's gradient (None:
        the pair has none, and the tracks start again after it)."""
        t0 = time.thread_time()
        windows = self._windows.add(frame, flows, gradient_prev)  # chained here: the flows need not be kept
        window = windows[0] if windows else None
        observes = window is not None and may_observe_focal(window.tracks, self.K, self.settings)
        self.seconds += time.thread_time() - t0
        if not observes:  # too few tracks, no motion, hardly a turn
            return
        self._pending = [f for f in self._pending if not f.done()]
        if len(self._pending) >= self.MAX_PENDING:
            self.windows_skipped += 1
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="savo-calib-check")
        self.windows_tried += 1
        self._pending.append(self._pool.submit(self._fit, window.first_frame, window.tracks))

    def _fit(self, first: int, tracks: np.ndarray) -> None:
        t0 = time.thread_time()  # CPU time: the thread shares the cores (and the GIL) with the stream
        try:
            st = self.settings
            fit = calibrate_window(tracks, self.hw, self.K, estimate_principal_point=False, huber_px=st.huber_px,
                                   iterations=st.iterations, max_tracks=st.max_tracks, first_frame=first)
            if fit is not None and observing_windows([fit], st):
                self.fits.append(fit)
                self._decide()
        finally:
            self.seconds += time.thread_time() - t0

    def _decide(self) -> None:
        recent = self.fits[self._since:]
        f = focal_change(recent, self._reference, last=self.AGREE)
        if f is None:
            return
        # Given intrinsics that no earlier window confirmed are not this video's; where earlier
        # windows agreed with them (or they were an estimate or the prior) the video changed.
        confirmed = any(abs(math.log(c.fx / self._reference)) < 0.05 for c in recent[: -self.AGREE])
        kind = "disagrees" if self.source == "given" and not self.events and not confirmed else "changed"
        s = self.native_scale
        event = FocalEvent(kind, recent[-self.AGREE].first_frame, s * self._reference, s * f, self.AGREE)
        self.events.append(event)
        self._reference, self._since = f, len(self.fits) - self.AGREE  # the event's windows count for the new focal length
        if kind == "disagrees":
            log.warning("the given focal length %.1f px differs from the one the video shows, %.1f px (%d windows from "
                        "frame %d on): check the calibration (another camera, another image size, a crop or a zoom?)",
                        event.fx_reference, event.fx_video, event.windows, event.frame)
        elif self.source == "prior" and len(self.events) == 1:
            log.info("the video's turns show a focal length of %.1f px against the prior %.1f (%d windows from frame %d "
                     "on)", event.fx_video, event.fx_reference, event.windows, event.frame)
        else:
            log.warning("the focal length the video shows changed at about frame %d: %.1f -> %.1f px (%d windows; a "
                        "zoom?): the %s intrinsics in use no longer hold from there", event.frame, event.fx_reference,
                        event.fx_video, event.windows, self.source)

    def close(self) -> None:
        """Wait for the window being fitted and stop the thread."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def record(self, frames: int) -> dict:
        """summary.json's ``intrinsics.check``: windows fitted and observing, the focal length
        the observing windows since the last event show (their median, native px; None: none
        observed), the events, and the cost (CPU ms a frame of the ``frames`` run)."""
        self.close()
        recent = self.fits[self._since:]
        fx = None if not recent else round(self.native_scale * float(np.exp(np.median(np.log([c.fx for c in recent])))), 2)
        return {
            "windows_tried": self.windows_tried,
            "windows_skipped": self.windows_skipped,
            "windows_observing": len(self.fits),
            "fx_video": fx,
            "events": [{k: (round(v, 2) if isinstance(v, float) else v) for k, v in asdict(e).items()} for e in self.events],
            "cpu_ms_per_frame": round(1000.0 * self.seconds / max(1, frames), 2),
        }
