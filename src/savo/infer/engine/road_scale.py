"""The metric scale of the geometric stage: each step's length in metres from the road.

With the camera ``camera_height`` H metres above a flat road, the road in front of the car
(a crop below the principal point) is tracked by a DIS flow of its own, finer than the pose
flow's: the crop at ``road_width`` pixels (400, 0.65 of KITTI's 613-pixel native crop)
down to the flow's finest pyramid level (at the pose flow's 0.4 and its finest level, 0.2 of the native
size, the road's large near flow is smoothed: the steps come out a quarter too short), guided
by the last pair's road plane: the previous frame is warped onto the new one by that plane's
homography under the last pair's motion, so the flow measures only what is left (DIS reads
a large flow short even at its finest level, and a short road flow is a road too far: the
steps came out 3 % short). The flow is
forward only; its grid points are kept where they lie within ``road_epipolar_px`` of their
epipolar line under the pair's pose (:func:`savo.geometry.two_view.epipolar_distance`: the
test of a flow error or a moving car that needs no backward flow). :meth:`RoadScale.track`
runs beside the pose flow, on whichever of the engine's two threads is free first
(:meth:`savo.infer.engine.odometry.Odometry.process`). The points are triangulated
with the pair's unit-length pose and the road's plane fitted
(:func:`savo.geometry.two_view.road_plane`); its height ``h`` in units of the step gives
the step's length in metres, ``H / h``. The ratio of that length to the depth's length is the
metres per depth unit, :attr:`RoadScale.metric_factor` (the running median over the stream);
a step whose road fit fails or disagrees with the factor by more than
:data:`ROAD_AGREEMENT` takes the depth's length times the factor (``length_source``:
``road`` or the depth's source).
"""

from __future__ import annotations

import bisect
import time
from dataclasses import dataclass

import numpy as np

from savo.geometry.two_view import (
    backproject_points,
    epipolar_distance,
    flow_correspondences,
    plane_homography,
    road_plane,
    triangulate_depth,
)

__all__ = ["RoadScale", "RoadTrack", "ROAD_AGREEMENT", "dis_flow"]

#: A road-height step length within this factor of the depth's length times the running
#: metric factor is accepted; further off, the fit is taken for a failure (a car in front).
ROAD_AGREEMENT = 1.4

DIS_PRESETS = {"ultrafast": "DISOPTICAL_FLOW_PRESET_ULTRAFAST", "fast": "DISOPTICAL_FLOW_PRESET_FAST", "medium": "DISOPTICAL_FLOW_PRESET_MEDIUM"}


def dis_flow(preset: str, *, finest_scale: int | None = None, variational_iterations: int | None = None):
    """An OpenCV DIS instance of ``preset`` (its finest pyramid level ``finest_scale`` and its
    variational refinement's iterations ``variational_iterations`` where given)."""
    import cv2

    dis = cv2.DISOpticalFlow_create(getattr(cv2, DIS_PRESETS[preset]))
    if finest_scale is not None:
        dis.setFinestScale(finest_scale)
    if variational_iterations is not None:
        dis.setVariationalRefinementIterations(variational_iterations)
    return dis


@dataclass
class RoadTrack:
    """The road crop's flow of one pair (:meth:`RoadScale.track`), native pixels."""

    p_prev: np.ndarray  # (N, 2) grid points of the previous frame's road crop
    p_new: np.ndarray  # (N, 2) where the forward flow takes them in the new frame
    ms: float  # wall time of the track


class RoadScale:
    """The road's metric step lengths of one stream.

    Args:
        K_native: (3, 3) intrinsics of the native frames.
        native_hw: (h, w) of the native frames.
        settings: the geometric stage's settings (``road_*``, ``flow_preset``,
            ``min_parallax_deg``: :class:`savo.infer.engine.geometric_pose.GeometricPoseSettings`).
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
        # The crop's size at road_width (at least 16 pixels a side, DIS's smallest).
        scale = min(1.0, st.road_width / (right - left))
        self.flow_hw = (max(16, round((h0 - top) * scale)), max(16, round((right - left) * scale)))
        self._grid_step = max(1, round(st.road_grid_step * scale))
        # The flow down to its finest level (the presets stop one above it): the road's
        # height sets the metric scale, and a smoothed large flow reads as a higher road. Two
        # variational refinement iterations, not the preset's 5: a fifth of the flow's time
        # saved, the same path lengths on KITTI 06 and 07; none smooths a small image's road
        # (the 384x128 ray-cast world's steps 5 % short, against 3 % with two).
        self._forward = dis_flow(st.flow_preset, finest_scale=0)
        self._forward.setVariationalRefinementIterations(2)
        self.reset()

    def reset(self) -> None:
        self._prev_grey: np.ndarray | None = None  # the previous native frame (the guided warp's source)
        self._prev_road: np.ndarray | None = None
        self._guide: tuple[np.ndarray, np.ndarray, float] | None = None  # (T_prev_new, normal, height) of the last fit
        self._factors: list[float] = []  # kept sorted: the median of an endless stream in O(1)

    def _crop(self, grey_native: np.ndarray) -> np.ndarray:
        """The road crop of a (h0, w0) uint8 grey frame at :attr:`flow_hw` (area interpolation)."""
        import cv2

        top, bottom, left, right = self.road_window
        road = grey_native[top:bottom, left:right]
        h, w = self.flow_hw
        if road.shape != (h, w):
            road = cv2.resize(road, (w, h), interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(road)

    def track(self, grey_native: np.ndarray) -> RoadTrack | None:
        """The road crop's forward flow from the previous frame to this (h0, w0) uint8 grey
        frame, on a grid of ``road_grid_step`` native pixels; None for the first frame.

        Guided by the last pair whose road was fitted (:meth:`step_metres`, the pair just
        before this one): the previous frame is warped onto this one by that road plane's
        homography under that pair's motion (a constant velocity), and the flow measures
        only what is left. Why: the road's near flow is large (tens of pixels), and DIS
        reads large flows short, which puts the road too far and the steps 3 % short on
        KITTI 06 and 07 (given the true poses); the small residual flow of the warped frame
        halves that. Without a guide (the first pair, after a pair with no road fit) the
        flow runs on the frames as they are.
        """
        import cv2

        t0 = time.perf_counter()
        road = self._crop(grey_native)
        prev, self._prev_road = self._prev_road, road
        prev_grey, self._prev_grey = self._prev_grey, grey_native
        guide, self._guide = self._guide, None
        if prev is None:
            return None
        top, bottom, left, right = self.road_window
        H = None
        if guide is not None:
            H = plane_homography(self.K_native, *guide)
            # The previous frame resampled at the new crop's native pixels (x + left, y + top).
            offset = np.array([[1.0, 0.0, left], [0.0, 1.0, top], [0.0, 0.0, 1.0]])
            warped = cv2.warpPerspective(prev_grey, np.linalg.inv(H) @ offset, (right - left, bottom - top),
                                         flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
            h, w = self.flow_hw
            prev = warped if warped.shape == (h, w) else cv2.resize(warped, (w, h), interpolation=cv2.INTER_AREA)
        forward = self._forward.calc(prev, road, None)
        p_prev, p_new = flow_correspondences(forward, None, step=self._grid_step)
        h, w = self.flow_hw
        to_native = np.array([(right - left) / w, (bottom - top) / h])  # pixel centres at integers
        offset = np.array([left, top], dtype=np.float64) + 0.5 * to_native - 0.5
        p_prev, p_new = p_prev * to_native + offset, p_new * to_native + offset
        if H is not None:  # back to the previous frame's pixels; kept where they lay in its road crop
            back = np.concatenate([p_prev, np.ones((len(p_prev), 1))], axis=1) @ np.linalg.inv(H).T
            with np.errstate(divide="ignore", invalid="ignore"):
                p_prev = back[:, :2] / back[:, 2:]
            inside = (p_prev[:, 0] >= left) & (p_prev[:, 0] <= right - 1) & (p_prev[:, 1] >= top) & (p_prev[:, 1] <= bottom - 4)
            p_prev, p_new = p_prev[inside], p_new[inside]
        return RoadTrack(p_prev, p_new, 1000.0 * (time.perf_counter() - t0))

    def step_metres(self, track: RoadTrack, T_prev_new: np.ndarray) -> float | None:
        """The step's length in metres from the road plane triangulated from ``track``, or
        None; ``T_prev_new``: (4, 4) the pair's pose with a unit translation."""
        st = self.settings
        on_line = epipolar_distance(track.p_prev, track.p_new, self.K_native, T_prev_new) < st.road_epipolar_px
        p_prev, p_new = track.p_prev[on_line], track.p_new[on_line]
        tri = triangulate_depth(p_prev, p_new, self.K_native, T_prev_new)
        z = tri.depth_new
        good = np.isfinite(z) & (tri.parallax_deg >= st.min_parallax_deg)
        plane = road_plane(backproject_points(p_new[good], z[good], self.K_native))
        if plane is None:
            return None
        # The next pair's guide: this pair's motion, the road in its new camera.
        self._guide = (np.asarray(T_prev_new, dtype=np.float64).copy(), plane.normal, plane.height)
        return self.camera_height / plane.height

    @property
    def metric_factor(self) -> float | None:
        """Metres per depth unit (the median over the steps with a road fit), None before the
        first such step."""
        f, n = self._factors, len(self._factors)
        if n == 0:
            return None
        return f[n // 2] if n % 2 else 0.5 * (f[n // 2 - 1] + f[n // 2])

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
