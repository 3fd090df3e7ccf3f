"""The metric scale of the geometric stage: each step's length in metres from the road.

With the camera ``camera_height`` H metres above a flat road, the road in front of the car
(a crop below the principal point, at the native resolution: at half resolution the road's
large near flow is smoothed, which biases its height) is triangulated with the pair's
unit-length pose and its plane fitted (:func:`savo.geometry.two_view.fit_road_plane`); its
height ``h`` in units of the step gives the step's length in metres, ``H / h``. The ratio
of that length to the depth's length is the metres per depth unit,
:attr:`RoadScale.metric_factor` (the running median over the stream); a step whose road fit
fails or disagrees with the factor by more than :data:`ROAD_AGREEMENT` takes the depth's
length times the factor (``length_source``: ``road`` or the depth's source).
"""

from __future__ import annotations

import bisect

import numpy as np

from savo.geometry.two_view import backproject_points, fit_road_plane, flow_correspondences, triangulate_depth

__all__ = ["RoadScale", "ROAD_AGREEMENT", "dis_flow"]

#: A road-height step length within this factor of the depth's length times the running
#: metric factor is accepted; further off, the fit is taken for a failure (a car in front).
ROAD_AGREEMENT = 1.4

DIS_PRESETS = {"ultrafast": "DISOPTICAL_FLOW_PRESET_ULTRAFAST", "fast": "DISOPTICAL_FLOW_PRESET_FAST", "medium": "DISOPTICAL_FLOW_PRESET_MEDIUM"}


def dis_flow(preset: str, *, finest_scale: int | None = None):
    """An OpenCV DIS instance of ``preset`` (its finest pyramid level ``finest_scale`` if given)."""
    import cv2

    dis = cv2.DISOpticalFlow_create(getattr(cv2, DIS_PRESETS[preset]))
    if finest_scale is not None:
        dis.setFinestScale(finest_scale)
    return dis


class RoadScale:
    """The road's metric step lengths of one stream.

    Args:
        K_native: (3, 3) intrinsics of the native frames.
        native_hw: (h, w) of the native frames.
        settings: the geometric stage's settings (``road_*``, ``flow_preset``,
            ``max_fb_error_px``, ``min_parallax_deg``:
            :class:`savo.infer.engine.geometric_pose.GeometricPoseSettings`).
        camera_height: metres above the road.
    """

    def __init__(self, K_native: np.ndarray, native_hw: tuple[int, int], settings, camera_height: float):
        self.settings = st = settings
        self.camera_height = camera_height
        self.K_native = np.asarray(K_native, dtype=np.float64)
        h0, w0 = int(native_hw[0]), int(native_hw[1])
        cx, cy = self.K_native[0, 2], self.K_native[1, 2]
        top = int(np.clip(round(cy + st.road_below_centre * h0), 0, h0 - 16))
        left = int(np.clip(round(cx - st.road_half_width * w0), 0, w0 - 16))
        right = int(np.clip(round(cx + st.road_half_width * w0), left + 16, w0))
        self.road_window = (top, h0, left, right)  # rows, columns of the native frame
        # The road's flow at full resolution (the presets stop one pyramid level above it):
        # its height sets the metric scale, and a smoothed large flow reads as a higher road.
        self._forward = dis_flow(st.flow_preset, finest_scale=0)
        self._backward = dis_flow(st.flow_preset, finest_scale=0)
        self.reset()

    def reset(self) -> None:
        self._prev_road: np.ndarray | None = None
        self._factors: list[float] = []  # kept sorted: the median of an endless stream in O(1)

    def advance(self, grey_native: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        """(the previous frame's road crop or None, this frame's) of a (h0, w0) uint8 grey frame."""
        top, bottom, left, right = self.road_window
        road = np.ascontiguousarray(grey_native[top:bottom, left:right])
        road_prev, self._prev_road = self._prev_road, road
        return road_prev, road

    @property
    def metric_factor(self) -> float | None:
        """Metres per depth unit (the median over the steps with a road fit), None before the
        first such step."""
        f, n = self._factors, len(self._factors)
        if n == 0:
            return None
        return f[n // 2] if n % 2 else 0.5 * (f[n // 2 - 1] + f[n // 2])

    def step_metres(self, road_prev: np.ndarray, road_new: np.ndarray, T_prev_new: np.ndarray) -> float | None:
        """The step's length in metres from the road plane triangulated in the crop, or None;
        ``T_prev_new``: (4, 4) the pair's pose with a unit translation."""
        st = self.settings
        top, _, left, _ = self.road_window
        forward = self._forward.calc(road_prev, road_new, None)
        backward = self._backward.calc(road_new, road_prev, None)
        p_prev, p_new = flow_correspondences(forward, backward, step=st.road_grid_step, max_fb_error=st.max_fb_error_px)
        offset = np.array([left, top], dtype=np.float64)
        p_prev, p_new = p_prev + offset, p_new + offset
        tri = triangulate_depth(p_prev, p_new, self.K_native, T_prev_new)
        z = tri.depth_new
        good = np.isfinite(z) & (tri.parallax_deg >= st.min_parallax_deg)
        fit = fit_road_plane(backproject_points(p_new[good], z[good], self.K_native))
        return None if fit is None else self.camera_height / fit[0]

    def metric_length(self, length: float, source: str, road_m: float | None) -> tuple[float, str]:
        """(metres, ``road`` | ``source``) of a step whose length in depth units is ``length``
        (from ``source``) and whose road gave ``road_m`` metres (None: no road fit)."""
        factor = self.metric_factor
        if road_m is not None and length > 0:
            agrees = factor is None or 1.0 / ROAD_AGREEMENT <= road_m / (factor * length) <= ROAD_AGREEMENT
            bisect.insort(self._factors, road_m / length)
            if agrees:
                return road_m, "road"
            factor = self.metric_factor
        return (length * factor, source) if factor is not None else (length, source)
