"""The depth stage of the online engine: each frame's depth at the input's native size, in
the trajectory's units, sharpened by the geometry (:mod:`savo.geometry.depth_fusion`).

Per frame, after the step's pose is decided (:class:`savo.infer.engine.odometry.Odometry`):
the learned depth (DepthNet's, at the network size), the geometric stage's DIS flows of the
pair (forward and backward, at its resolution: :class:`TwoViewObservation`) and the step
``T_{t-1}_t`` go into :func:`savo.geometry.depth_fusion.fuse_frame`, whose map (at half the
geometry resolution) is resized bilinearly to the native size. The stage keeps what the next
frame needs: the previous frame's measurements and the last scale that came from points.

Each frame records where its depth came from (:class:`DepthFrame`):

- ``source``: ``fused`` (triangulated points, carried measurements or the road plane
  corrected the learned depth somewhere) or ``learned`` (nothing measured: the first frame,
  a frame the geometric stage declined, a standstill or pure rotation with nothing carried,
  a blank wall);
- ``scale_source``: ``frame`` (the learned depth scaled to this frame's triangulated points),
  ``last`` (too few points: the last such frame's scale), ``none`` (no frame with points
  yet: the learned depth times ``depth_scale``; ``savo infer`` writes such frames once a
  scale is known);
- ``coverage``: the share of the image whose depth is at least half geometry.

The steps used are those the geometric stage trusts (``geometric``, ``stationary``,
``rotation``); a ``fallback:*`` step (the network's pose) triangulates nothing and breaks
the chain of carried measurements.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from savo.geometry.depth_fusion import FrameFusion, FusionSettings, fuse_frame, resize_depth

__all__ = ["DepthStage", "DepthFrame", "TRUSTED_STEPS"]

#: Pose sources whose step the depth stage triangulates with and carries measurements by.
TRUSTED_STEPS = ("geometric", "stationary", "rotation")


@dataclass
class DepthFrame:
    """One frame's depth from :meth:`DepthStage.process`.

    Attributes:
        depth: (H0, W0) float32 native-size depth, positive and finite, in the step's units
            (metres with ``camera_height``).
        source: ``fused`` | ``learned``.
        coverage: share of the pixels whose depth is at least half geometry (0 for ``learned``).
        scale: the factor applied to the learned depth.
        scale_source: ``frame`` | ``last`` | ``none``.
        ms: wall time of the stage.
    """

    depth: np.ndarray
    source: str
    coverage: float
    scale: float
    scale_source: str
    ms: float


class DepthStage:
    """The depth stage of one stream.

    Args:
        K_geometry: (3, 3) intrinsics at the geometric stage's resolution (its flows').
        native_hw: (H0, W0) of the input frames.
        settings: :class:`savo.geometry.depth_fusion.FusionSettings` (None: the defaults).
    """

    def __init__(self, K_geometry: np.ndarray, native_hw: tuple[int, int], settings: FusionSettings | None = None):
        self.K = np.asarray(K_geometry, dtype=np.float64)
        self.native_hw = (int(native_hw[0]), int(native_hw[1]))
        self.settings = settings or FusionSettings()
        self.reset()

    def reset(self) -> None:
        self._previous: FrameFusion | None = None
        self.last_scale: float | None = None  # the last scale that came from a frame's points

    @property
    def last(self) -> FrameFusion | None:
        """The last frame's fusion, from which the next frame carries (None: nothing measured for it)."""
        return self._previous

    def seed_scale(self, scale: float | None) -> None:
        """Start from a known scale (``--resume``: the last frame written's), so that the frames
        before this stream's first triangulated one are scaled as the run before them."""
        if scale is not None and np.isfinite(scale) and scale > 0:
            self.last_scale = float(scale)

    def process(self, learned: np.ndarray, flows: tuple[np.ndarray, np.ndarray] | None, T_prev_new: np.ndarray | None,
                unscaled: float = 1.0) -> DepthFrame:
        """The frame's depth.

        Args:
            learned: (h, w) positive learned depth of the new frame (network size, model units).
            flows: ``(F(prev, new), F(new, prev))``, (H, W, 2) each at the geometry
                resolution (the geometric stage's forward and backward flows), or None.
            T_prev_new: (4, 4) the step (a :data:`TRUSTED_STEPS` source's), or None.
            unscaled: the learned depth's factor while no scale is known (``depth_scale``).
        """
        t0 = time.perf_counter()
        if flows is None or T_prev_new is None:
            self._previous = None  # no pose: nothing carries over
            scale, source = (self.last_scale, "last") if self.last_scale is not None else (unscaled, "none")
            depth = resize_depth(np.asarray(learned, dtype=np.float32) * np.float32(scale), self.native_hw)
            return DepthFrame(self._positive(depth), "learned", 0.0, float(scale), source, 1000.0 * (time.perf_counter() - t0))
        forward, backward = flows
        fused = fuse_frame(np.asarray(learned, dtype=np.float32), backward, forward, self.K, T_prev_new,
                           previous=self._previous, fallback_scale=self.last_scale if self.last_scale is not None else unscaled,
                           settings=self.settings)
        self._previous = fused
        scale_source = fused.scale_source if fused.scale_source != "last" or self.last_scale is not None else "none"
        if fused.scale_source == "frame":
            self.last_scale = fused.scale
        depth = resize_depth(fused.depth, self.native_hw)
        source = "fused" if fused.points > 0 else "learned"
        return DepthFrame(self._positive(depth), source, fused.coverage, fused.scale, scale_source,
                          1000.0 * (time.perf_counter() - t0))

    @staticmethod
    def _positive(depth: np.ndarray) -> np.ndarray:
        """No NaN or zero reaches a map (the fusion guarantees it; a learned map with holes
        takes its median there)."""
        good = np.isfinite(depth) & (depth > 0)
        if good.all():
            return depth
        fill = np.float32(np.median(depth[good])) if good.any() else np.float32(1.0)
        return np.where(good, depth, fill).astype(np.float32)
