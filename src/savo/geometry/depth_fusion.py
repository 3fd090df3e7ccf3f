"""Depth fusion: dense triangulation of a frame from its optical flow and known poses, fused
with a learned depth map.

Pure numpy / OpenCV functions of one frame; what carries over from frame to frame (the
measurements of the frames before) goes in and comes out as a value (:class:`FrameFusion`).
Conventions of :mod:`savo.geometry`: pixels ``(u, v)`` with centres at integers, camera x
right / y down / z forward, ``T_ref_cur`` maps points of the current camera into the
reference camera (``inv(pose[ref]) @ pose[cur]`` of camera-to-world poses; the geometric
stage's ``T_prev_new`` is ``T_ref_cur`` with the previous frame as the reference). Flows are
OpenCV / DIS arrays ``(H, W, 2)`` of ``(du, dv)`` pixels on the grid of their first image:
``F(a, b)`` takes pixel ``p`` of a to ``p + F(a, b)[p]`` in b. Depths are z in the current
camera, in the units of the poses' translations (metres for a metric trajectory).

The steps (:func:`fuse_frame` runs them in order):

1. :func:`triangulate_flow`: every pixel of the current frame triangulated against the
   previous one, with its parallax, its forward-backward flow error and its distance to the
   epipolar line of the pose; :func:`triangulation_confidence` turns those into a log-depth
   standard deviation (``inf`` where the point is not to be trusted: near the epipole, on
   the sky, at a standstill or in a pure rotation there is no parallax; a moving object
   leaves the epipolar line);
2. :func:`propagate_depth`: the measurements of the frames before carried into this frame
   by the flow and the pose (the prediction of a per-pixel filter in log depth), combined
   with the new ones (:func:`combine_measurements`): the baseline grows over frames where
   one frame's parallax is small;
3. :func:`frame_scale`: the learned map's scale against the triangulated points (the median
   of their log ratio): the learned depth in the trajectory's units, frame by frame;
4. :func:`fit_ground_plane` / :func:`ground_depth`: the road's plane from the triangulated
   points in front of the car; where the scaled learned depth is near the plane's depth, the
   plane is one more measurement (the road is flat and textureless: its own points are few);
5. :func:`fuse_depth`: the log ratio of measured to scaled learned depth is spread over the
   image by a normalised convolution within layers of the learned depth (a one-dimensional
   bilateral grid: a car's points correct the car, not the road behind it) and weighed
   against the learned depth's prior, so that far from any measurement the learned depth
   stays;
6. :func:`resize_depth`: to the native size, bilinearly.

Nothing here returns NaN or a zero depth: pixels without geometry keep the learned depth.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from savo.geometry.arrays import check_array, check_pinhole_K

__all__ = [
    "FusionSettings",
    "DenseTriangulation",
    "GroundPlane",
    "FusedDepth",
    "FrameFusion",
    "triangulate_flow",
    "triangulation_confidence",
    "combine_measurements",
    "propagate_depth",
    "frame_scale",
    "fit_ground_plane",
    "ground_depth",
    "fuse_depth",
    "fuse_frame",
    "resize_depth",
]


def _check_T(T, func: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{func}: T_ref_cur must be a finite 4x4 transform, got shape {T.shape}")
    return T


@dataclass(frozen=True)
class FusionSettings:
    """Thresholds and weights of the fusion (pixels are those of the flows given to
    :func:`fuse_frame`; the defaults are those measured on KITTI seq 06 with the geometric
    stage's 490x148 flows, ``docs/experiments/real_video.md``, "Depth on real video").

    Attributes:
        work_scale: :func:`fuse_frame` works at this fraction of the flows' size (the
            geometric stage's DIS stops one pyramid level above its finest, so its flows hold
            no finer detail: on seq 06 half the size gives abs_rel 0.146 for 0.1455 at a
            third of the time); the pixel settings below are scaled with it.
        max_fb_px: a pixel's flow is trusted where the forward-backward error is below this.
        max_epipolar_px: and where its match lies this close to the epipolar line of the pose
            (further: a moving object or a wrong flow).
        min_parallax_px: the match minus where the rotation alone takes the pixel (the flow the
            translation makes) at least this: near the epipole, on the sky, at a standstill
            the depth is not observable.
        flow_sigma_px: the flow's error where it passes the checks (half the fb error added):
            a triangulated log depth has the standard deviation ``sigma_px / parallax_px``,
        sigma_floor: with this added in quadrature (what parallax does not take away: the
            flow's smoothing at depth edges, the pose's error).
        max_sigma: a triangulated point less certain than this (log depth) takes no part.
        max_disagreement: a measurement whose log depth differs from the scaled learned depth
            by more than this takes no part (a moving object that keeps to the epipolar line,
            an oncoming car; a smooth wrong flow that passes the fb check).
        learned_sigma: the learned depth's log-depth standard deviation (the weight of the
            prior the geometry corrects).
        spread_px: the reach of one measurement's correction (Gaussian sigma, flow pixels).
        prior_points: the learned depth weighs, at each pixel, as much as this many
            measurements of ``learned_sigma`` there.
        layers: the depth layers of the bilateral grid (log learned depth, 5th to 95th
            percentile of the frame).
        min_scale_points: fewer trusted points: no frame scale (:func:`frame_scale` gives
            None; the caller keeps the last good one).
        process_sigma: the error a carried measurement gains per frame (pose, flow).
        road_below_centre, road_half_width: the points that fit the road's plane, as
            fractions of the image: rows from ``cy + road_below_centre * h`` down, columns
            within ``road_half_width * w`` of ``cx`` (the geometric stage's road window).
        plane_sigma: the road plane's log-depth standard deviation as a measurement.
        plane_gate: the plane measures a pixel only where its depth is within this (log) of
            the scaled learned depth (a car, a kerb, a wall stand above the plane).
        plane_max_heights: and nearer than this many camera heights (the far road is noise),
        plane_min_slope: and where the learned log depth falls down the image at least this
            share of the plane's rate (the road's depth shrinks row by row, a standing
            object's stays: the plane must not flatten a car's lower half onto the road).
    """

    work_scale: float = 0.5
    max_fb_px: float = 0.5
    max_epipolar_px: float = 1.0
    min_parallax_px: float = 1.0
    flow_sigma_px: float = 0.25
    sigma_floor: float = 0.05
    max_sigma: float = 0.25
    max_disagreement: float = 1.0
    learned_sigma: float = 0.2
    spread_px: float = 12.0
    prior_points: float = 16.0
    layers: int = 8
    min_scale_points: int = 200
    process_sigma: float = 0.05
    road_below_centre: float = 0.12
    road_half_width: float = 0.25
    plane_sigma: float = 0.15
    plane_gate: float = 0.6
    plane_max_heights: float = 28.0
    plane_min_slope: float = 0.3

    def scaled(self, factor: float) -> FusionSettings:
        """These settings for flows ``factor`` times the size (pixel quantities scaled)."""
        f = float(factor)
        return dataclasses.replace(self, max_fb_px=self.max_fb_px * f, max_epipolar_px=self.max_epipolar_px * f,
                                   min_parallax_px=self.min_parallax_px * f, flow_sigma_px=self.flow_sigma_px * f,
                                   spread_px=self.spread_px * f, work_scale=1.0)

    def __post_init__(self):
        for name in ("max_fb_px", "max_epipolar_px", "flow_sigma_px", "max_sigma", "max_disagreement", "learned_sigma",
                     "spread_px", "prior_points", "plane_sigma", "plane_gate", "plane_max_heights"):
            if not getattr(self, name) > 0:
                raise ValueError(f"FusionSettings.{name} must be positive, got {getattr(self, name)}")
        if not 0.05 <= self.work_scale <= 1.0:
            raise ValueError(f"FusionSettings.work_scale must be in [0.05, 1], got {self.work_scale}")
        if self.layers < 1 or self.min_scale_points < 1:
            raise ValueError(f"FusionSettings: layers and min_scale_points must be >= 1, got {self.layers}, {self.min_scale_points}")


class DenseTriangulation(NamedTuple):
    """Per pixel of the current frame (all (H, W) float32, NaN depth where not triangulated)."""

    depth: np.ndarray  # z in the current camera, units of T_ref_cur's translation
    parallax_px: np.ndarray  # |match - rotation-only match|: the flow the translation makes
    fb_px: np.ndarray  # forward-backward error of the flow
    epipolar_px: np.ndarray  # distance of the match to the pixel's epipolar line in the reference


class FusedDepth(NamedTuple):
    """A fused depth map and where it came from.

    Attributes:
        depth: (H, W) float32, positive and finite everywhere.
        support: (H, W) float32 in [0, 1): how much of each pixel's value is geometry (the
            spread measurements' weight against the learned depth's prior).
        coverage: the share of pixels whose ``support`` is above one half.
        points: the number of measurements that took part.
    """

    depth: np.ndarray
    support: np.ndarray
    coverage: float
    points: int


class FrameFusion(NamedTuple):
    """What :func:`fuse_frame` gives for one frame.

    Attributes:
        depth: (H, W) float32 fused depth at the flow's resolution, in the pose's units.
        support, coverage, points: as :class:`FusedDepth`.
        scale: the factor applied to the learned depth (its units to the pose's).
        scale_source: ``frame`` (this frame's points), ``last`` (the caller's
            ``fallback_scale``: too few points) or ``none`` (neither: factor 1).
        measured: (H, W) float32 log-depth measurements of this frame (triangulated and
            carried; NaN where none), and ``measured_sigma`` their standard deviations
            (``inf`` where none): pass both to the next frame's :func:`fuse_frame`.
        plane: the road plane of this frame's points, or None.
    """

    depth: np.ndarray
    support: np.ndarray
    coverage: float
    points: int
    scale: float
    scale_source: str
    measured: np.ndarray
    measured_sigma: np.ndarray
    plane: GroundPlane | None


@functools.lru_cache(maxsize=8)
def _grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) float32 column and row of every pixel (read-only, shared)."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    u.flags.writeable = v.flags.writeable = False
    return u, v


def _follow(flow: np.ndarray):
    """(u, v, flow, u', v'): the float32 pixel grid of an (H, W, 2) flow, the flow as float32,
    and where each pixel lands in the other frame (u + flow_x, v + flow_y)."""
    u, v = _grid(flow.shape[0], flow.shape[1])
    f = flow.astype(np.float32, copy=False)
    return u, v, f, u + f[..., 0], v + f[..., 1]


def triangulate_flow(flow_cur_ref: np.ndarray, flow_ref_cur: np.ndarray, K: np.ndarray, T_ref_cur: np.ndarray) -> DenseTriangulation:
    """Every pixel of the current frame triangulated against a reference frame.

    The closest points of the two viewing rays (midpoint, as
    :func:`savo.geometry.two_view.triangulate_depth`, vectorised over the image): pixel ``p`` of the current frame and
    its match ``q = p + F(cur, ref)[p]``; the forward-backward error
    ``|F(cur, ref)[p] + F(ref, cur)[q]|``; the distance of ``q`` to the epipolar line
    ``F p`` of the pose; the parallax in pixels ``|q - H p|`` with ``H = K R K^-1`` the
    rotation's homography.

    Args:
        flow_cur_ref: (H, W, 2) flow ``F(cur, ref)`` on the grid of the current frame.
        flow_ref_cur: (H, W, 2) flow ``F(ref, cur)`` on the grid of the reference frame.
        K: (3, 3) intrinsics at the flows' resolution.
        T_ref_cur: (4, 4) pose, points of the current camera into the reference camera; the
            depth comes out in the units of its translation.
    Returns:
        A :class:`DenseTriangulation` ((H, W) float32 arrays; NaN depth where the rays do not
        meet in front of both cameras).
    """
    import cv2

    dims = check_array("flow_cur_ref", flow_cur_ref, ("H", "W", 2), "triangulate_flow")
    check_array("flow_ref_cur", flow_ref_cur, ("H", "W", 2), "triangulate_flow", dims)
    K = check_pinhole_K(K, "triangulate_flow")
    T = _check_T(T_ref_cur, "triangulate_flow")
    h, w = dims["H"], dims["W"]
    u, v, f, qu, qv = _follow(flow_cur_ref)
    back = cv2.remap(flow_ref_cur.astype(np.float32, copy=False), qu, qv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    fb = np.hypot(f[..., 0] + back[..., 0], f[..., 1] + back[..., 1])
    outside = (qu < 0) | (qu > w - 1) | (qv < 0) | (qv > h - 1)
    fb[outside] = np.inf

    # In float64: the normal equations of nearly parallel rays cancel (2 px of parallax at
    # f = 220 px leaves 1e-4 of the determinant: float32 would lose a third of a percent).
    R, t = T[:3, :3], T[:3, 3]
    Ki = np.linalg.inv(K)
    # Rays at z = 1: a = K^-1 p (current), b = K^-1 q (reference).
    qu, qv = qu.astype(np.float64), qv.astype(np.float64)
    ax, ay = Ki[0, 0] * u.astype(np.float64) + Ki[0, 2], Ki[1, 1] * v.astype(np.float64) + Ki[1, 2]
    bx, by = Ki[0, 0] * qu + Ki[0, 2], Ki[1, 1] * qv + Ki[1, 2]
    # The current ray in the reference frame: d = R a; the reference ray b; origins t and 0.
    dx = R[0, 0] * ax + R[0, 1] * ay + R[0, 2]
    dy = R[1, 0] * ax + R[1, 1] * ay + R[1, 2]
    dz = R[2, 0] * ax + R[2, 1] * ay + R[2, 2]
    # Midpoint: z_cur d + t = s b (least squares in z_cur, s).
    dd = dx * dx + dy * dy + dz * dz
    bb = bx * bx + by * by + 1.0
    db = dx * bx + dy * by + dz
    dt = dx * t[0] + dy * t[1] + dz * t[2]
    bt = bx * t[0] + by * t[1] + t[2]
    det = dd * bb - db * db
    with np.errstate(divide="ignore", invalid="ignore"):
        z_cur = (db * bt - bb * dt) / det
        s = (dd * bt - db * dt) / det
    depth = np.where((det > 1e-12) & (z_cur > 0) & (s > 0) & np.isfinite(z_cur), z_cur, np.nan).astype(np.float32)

    # The rotation's homography: where a point at infinity would land.
    hz = np.where(np.abs(dz) > 1e-6, dz, 1e-6)
    hu, hv = K[0, 0] * dx / hz + K[0, 2], K[1, 1] * dy / hz + K[1, 2]
    parallax = np.hypot(qu - hu, qv - hv).astype(np.float32)
    # Epipolar line in the reference image of pixel p: l = F p, F = K^-T [t]x R K^-1.
    tn = t / max(float(np.linalg.norm(t)), 1e-12)
    # [t]x d = t x d, then K^-T.
    cx_ = tn[1] * dz - tn[2] * dy
    cy_ = tn[2] * dx - tn[0] * dz
    cz_ = tn[0] * dy - tn[1] * dx
    l0, l1 = Ki[0, 0] * cx_, Ki[1, 1] * cy_
    l2 = Ki[0, 2] * cx_ + Ki[1, 2] * cy_ + cz_
    with np.errstate(divide="ignore", invalid="ignore"):
        epi = np.abs(l0 * qu + l1 * qv + l2) / np.sqrt(l0 * l0 + l1 * l1)
    epi = np.where(np.isfinite(epi), epi, np.inf).astype(np.float32)
    return DenseTriangulation(depth, parallax, fb.astype(np.float32), epi)


def triangulation_confidence(tri: DenseTriangulation, settings: FusionSettings | None = None) -> np.ndarray:
    """(H, W) float32 standard deviation of each triangulated log depth; ``inf`` where the
    point fails a check (forward-backward, epipolar, parallax, ``max_sigma``).

    ``sigma = hypot(sigma_floor, (flow_sigma_px + fb_px / 2) / parallax_px)``.
    """
    st = settings or FusionSettings()
    dims = check_array("tri.depth", tri.depth, ("H", "W"), "triangulation_confidence")
    for name in ("parallax_px", "fb_px", "epipolar_px"):
        check_array(f"tri.{name}", getattr(tri, name), ("H", "W"), "triangulation_confidence", dims)
    ok = np.isfinite(tri.depth) & (tri.fb_px < st.max_fb_px) & (tri.epipolar_px < st.max_epipolar_px)
    ok &= tri.parallax_px >= st.min_parallax_px
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = np.hypot(st.sigma_floor, (st.flow_sigma_px + 0.5 * tri.fb_px) / tri.parallax_px)
    ok &= sigma <= st.max_sigma
    return np.where(ok, sigma, np.inf).astype(np.float32)


def combine_measurements(depths: Sequence[np.ndarray], sigmas: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel, the inverse-variance mean of several log-depth measurements of one frame.

    Args:
        depths: K (H, W) depths in one unit, NaN where a measurement has none.
        sigmas: K (H, W) log-depth standard deviations, ``inf`` where none.
    Returns:
        ``(depth, sigma)``: (H, W) float32, ``exp(sum(w log z) / sum(w))`` and
        ``1 / sqrt(sum(w))`` with ``w = 1 / sigma^2``; NaN / ``inf`` where none.
    """
    if len(depths) == 0 or len(depths) != len(sigmas):
        raise ValueError(f"combine_measurements: need as many depth maps as sigma maps (at least one), got {len(depths)} and {len(sigmas)}")
    dims = check_array("depths[0]", depths[0], ("H", "W"), "combine_measurements")
    num = np.zeros(depths[0].shape, np.float32)
    den = np.zeros(depths[0].shape, np.float32)
    for i, (d, sg) in enumerate(zip(depths, sigmas)):
        check_array(f"depths[{i}]", d, ("H", "W"), "combine_measurements", dims)
        check_array(f"sigmas[{i}]", sg, ("H", "W"), "combine_measurements", dims)
        ok = np.isfinite(sg) & np.isfinite(d) & (d > 0)
        w = np.where(ok, 1.0 / np.maximum(sg, 1e-3) ** 2, 0.0).astype(np.float32)
        num += w * np.log(np.where(ok, d, 1.0))
        den += w
    has = den > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(has, np.exp(num / np.where(has, den, 1.0)), np.nan).astype(np.float32)
        sigma = np.where(has, 1.0 / np.sqrt(den), np.inf).astype(np.float32)
    return depth, sigma


def propagate_depth(prev_depth: np.ndarray, prev_sigma: np.ndarray, flow_cur_prev: np.ndarray, K: np.ndarray,
                    T_cur_prev: np.ndarray, *, process_sigma: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """The previous frame's depth carried into the current frame: the prediction step of a
    per-pixel filter in log depth.

    Pixel ``p`` of the current frame reads the previous depth at its match
    ``q = p + F(cur, prev)[p]`` (bilinearly in log depth); the point ``z K^-1 q`` moves into
    the current camera by ``T_cur_prev`` and its z is the prediction; its standard deviation
    is the previous one's with ``process_sigma`` added in quadrature (the pose's and the
    flow's error).

    Args:
        prev_depth: (H, W) positive depth of the previous frame.
        prev_sigma: (H, W) its log-depth standard deviation (``inf`` where unknown).
        flow_cur_prev: (H, W, 2) flow ``F(cur, prev)`` on the grid of the current frame.
        K: (3, 3) intrinsics at this resolution.
        T_cur_prev: (4, 4) points of the previous camera into the current camera (the same
            units as the depth).
    Returns:
        ``(depth, sigma)``: (H, W) float32 in the current frame; NaN / ``inf`` where the
        match leaves the image or the point lands behind the camera.
    """
    import cv2

    dims = check_array("prev_depth", prev_depth, ("H", "W"), "propagate_depth")
    check_array("prev_sigma", prev_sigma, ("H", "W"), "propagate_depth", dims)
    check_array("flow_cur_prev", flow_cur_prev, ("H", "W", 2), "propagate_depth", dims)
    K = check_pinhole_K(K, "propagate_depth")
    T = _check_T(T_cur_prev, "propagate_depth")
    h, w = dims["H"], dims["W"]
    u, v, f, qu, qv = _follow(flow_cur_prev)
    log_prev = np.log(np.maximum(np.where(np.isfinite(prev_depth), prev_depth, 1.0), 1e-6)).astype(np.float32)
    z = np.exp(cv2.remap(log_prev, qu, qv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE))
    sg = cv2.remap(np.minimum(prev_sigma, 1e3).astype(np.float32), qu, qv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    Ki = np.linalg.inv(K)
    x, y = z * (Ki[0, 0] * qu + Ki[0, 2]), z * (Ki[1, 1] * qv + Ki[1, 2])
    z_cur = (T[2, 0] * x + T[2, 1] * y + T[2, 2] * z + T[2, 3]).astype(np.float32)
    ok = (qu >= 0) & (qu <= w - 1) & (qv >= 0) & (qv <= h - 1) & (z_cur > 0) & (sg < 1e3) & np.isfinite(z_cur)
    depth = np.where(ok, z_cur, np.nan).astype(np.float32)
    sigma = np.where(ok, np.hypot(sg, process_sigma), np.inf).astype(np.float32)
    return depth, sigma


def resize_depth(depth: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """(h, w) depth -> (H, W) float32, bilinearly (``cv2.resize``, pixel centres aligned;
    in depth, not log depth: on seq 06 both give the same figures, and the exponential of a
    native-size map costs 2 ms).

    >>> resize_depth(np.full((2, 3), 4.0, np.float32), (4, 6)).shape
    (4, 6)
    """
    import cv2

    check_array("depth", depth, ("h", "w"), "resize_depth")
    H, W = int(hw[0]), int(hw[1])
    depth = depth.astype(np.float32, copy=False)
    if depth.shape == (H, W):
        return depth
    return cv2.resize(depth, (W, H), interpolation=cv2.INTER_LINEAR)


def frame_scale(learned: np.ndarray, depth: np.ndarray, sigma: np.ndarray, settings: FusionSettings | None = None) -> float | None:
    """The factor that brings ``learned`` to the units of the measured ``depth``.

    ``exp(median(log depth - log learned))`` over the trusted points (finite ``sigma``);
    with the trajectory in metres the scaled map is metres, frame by frame.

    Args:
        learned: (H, W) positive learned depth, at the measurements' resolution.
        depth, sigma: (H, W) measured depth and its log-depth standard deviation.
    Returns:
        The factor, or None with fewer than ``min_scale_points`` trusted points.
    """
    st = settings or FusionSettings()
    dims = check_array("learned", learned, ("H", "W"), "frame_scale")
    check_array("depth", depth, ("H", "W"), "frame_scale", dims)
    check_array("sigma", sigma, ("H", "W"), "frame_scale", dims)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(sigma) & np.isfinite(depth) & (depth > 0) & (learned > 0)
    if ok.sum() < st.min_scale_points:
        return None
    f = float(np.exp(np.median(np.log(depth[ok]) - np.log(learned[ok]))))
    return f if np.isfinite(f) and f > 0 else None


class GroundPlane(NamedTuple):
    """A plane ``n . X = height`` of camera points (``n`` unit, pointing down, +y)."""

    normal: np.ndarray  # (3,) float64
    height: float  # the camera's distance to the plane, in the points' units
    inliers: int


def fit_ground_plane(points: np.ndarray, *, band: float = 0.03, max_tilt_deg: float = 15.0, iterations: int = 8,
                     min_points: int = 100, max_points: int = 2000) -> GroundPlane | None:
    """The road below the camera from its triangulated points (robust least squares).

    Starts from the level plane through the median height of the points below the camera,
    then reweights (Tukey's biweight with the scale ``band * height``) and refits the plane
    by the weighted covariance's smallest eigenvector: the cars, kerbs and walls among the
    points drop out.

    Args:
        points: (N, 3) camera points (x right, y down, z forward), any unit; at most
            ``max_points`` of them, evenly over the list, take part.
    Returns:
        A :class:`GroundPlane` in the points' unit, or None with fewer than ``min_points``
        inliers, a normal tilted further than ``max_tilt_deg`` from the camera's y axis, or no
        finite fit.

    >>> rng = np.random.default_rng(0)
    >>> road = np.stack([rng.uniform(-5, 5, 500), np.full(500, 1.6), rng.uniform(5, 30, 500)], 1)
    >>> plane = fit_ground_plane(road)
    >>> round(plane.height, 3), bool(plane.normal[1] > 0.999)
    (1.6, True)
    """
    check_array("points", points, ("N", 3), "fit_ground_plane")
    X = points[np.all(np.isfinite(points), axis=1) & (points[:, 1] > 0)].astype(np.float64)
    if len(X) > max_points:  # evenly over the list: a few thousand points decide a plane
        X = X[np.linspace(0, len(X) - 1, max_points).astype(np.int64)]
    if len(X) < min_points:
        return None
    n, d = np.array([0.0, 1.0, 0.0]), float(np.median(X[:, 1]))
    for _ in range(iterations):
        e = (X @ n - d) / (band * d)
        wt = np.where(np.abs(e) < 1.0, (1.0 - e**2) ** 2, 0.0)
        if wt.sum() < min_points * 0.5:
            return None
        c = (wt[:, None] * X).sum(0) / wt.sum()
        D = X - c
        n = np.linalg.eigh((wt[:, None] * D).T @ D)[1][:, 0]
        n = n if n[1] > 0 else -n
        d = float(n @ c)
        if not (np.isfinite(d) and d > 0):
            return None
    inliers = int((np.abs(X @ n - d) < band * d).sum())
    if inliers < min_points or n[1] < np.cos(np.radians(max_tilt_deg)):
        return None
    return GroundPlane(n, d, inliers)


def ground_depth(plane: GroundPlane, K: np.ndarray, hw: tuple[int, int], *, max_depth: float | None = None) -> np.ndarray:
    """(H, W) float32 depth of the plane along each pixel's ray (NaN at and above its horizon,
    and beyond ``max_depth``)."""
    K = check_pinhole_K(K, "ground_depth")
    h, w = int(hw[0]), int(hw[1])
    u, v = _grid(h, w)
    Ki = np.linalg.inv(K)
    n = plane.normal
    # n . (z K^-1 p) = height  ->  z = height / (n . K^-1 p)
    denom = n[0] * (Ki[0, 0] * u + Ki[0, 2]) + n[1] * (Ki[1, 1] * v + Ki[1, 2]) + n[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(denom > 1e-6, plane.height / denom, np.nan)
    if max_depth is not None:
        z = np.where(z <= max_depth, z, np.nan)
    return z.astype(np.float32)


def _layer_spread(values: np.ndarray, weights: np.ndarray, guide: np.ndarray, st: FusionSettings) -> tuple[np.ndarray, np.ndarray]:
    """Normalised convolution of ``values`` with ``weights`` within layers of ``guide``.

    Returns ``(numerator, denominator)``, (H, W): per pixel, the Gaussian-weighted sums of
    ``w * v`` and ``w`` over the measurements of its layer (hat functions of the guide, so
    that neighbouring layers blend). The layers are splatted at the full size, blurred at a
    quarter of it (the Gaussian is wide) and sliced at the full size again.
    """
    import cv2

    h, w = guide.shape
    n = st.layers
    lo, hi = (float(x) for x in np.percentile(guide, [5, 95]))
    if n == 1 or not hi > lo:
        a = np.ones((h, w, 1), np.float32)
    else:
        centres = np.linspace(lo, hi, n, dtype=np.float32)
        a = np.clip(1.0 - np.abs(guide[..., None] - centres) / np.float32((hi - lo) / (n - 1)), 0.0, 1.0)
        a[..., 0] = np.where(guide < centres[0], 1.0, a[..., 0])  # the ends catch what lies beyond
        a[..., -1] = np.where(guide > centres[-1], 1.0, a[..., -1])
    f = 4 if min(h, w) >= 32 else 1
    sh, sw = max(1, h // f), max(1, w // f)
    sigma = max(0.5, st.spread_px / f)
    wv = weights * values
    num = np.zeros((h, w), np.float32)
    den = np.zeros((h, w), np.float32)
    for k in range(a.shape[2]):
        ak = np.ascontiguousarray(a[..., k])
        if not (ak * weights).any():
            continue  # no measurement in this layer: nothing to spread (num and den stay)
        for x, acc in ((wv, num), (weights, den)):
            low = cv2.GaussianBlur(cv2.resize(ak * x, (sw, sh), interpolation=cv2.INTER_AREA), (0, 0), sigma,
                                   borderType=cv2.BORDER_REPLICATE)
            acc += ak * cv2.resize(low, (w, h), interpolation=cv2.INTER_LINEAR)
    out = (num, den)
    return out[0], out[1]


def fuse_depth(learned: np.ndarray, depth: np.ndarray, sigma: np.ndarray, settings: FusionSettings | None = None) -> FusedDepth:
    """The learned depth corrected by the measurements, spread over the image.

    At the trusted measurements (finite ``sigma``, within ``max_disagreement`` of the
    learned depth in log) the correction ``r = log(depth / learned)`` with the weight
    ``1 / sigma^2``, spread by a normalised convolution within layers of the learned log
    depth and weighed against the learned depth's prior ``1 / learned_sigma^2``:
    ``c = sum(g w r) / (sum(g w) + p)`` with ``g`` the Gaussian of ``spread_px`` (unit mass,
    within the pixel's layer) and the prior ``p = prior_points / learned_sigma^2`` spread the
    same way; ``support = sum(g w) / (sum(g w) + p)``. Far from any measurement ``c`` goes to 0: the learned depth.

    Args:
        learned: (H, W) positive learned depth in the measurements' units (scaled:
            :func:`frame_scale`); non-finite or non-positive pixels take the map's median.
        depth, sigma: (H, W) measured depth (NaN where none) and its log-depth standard
            deviation (``inf`` where none).
    Returns:
        A :class:`FusedDepth` at (H, W).
    """
    st = settings or FusionSettings()
    dims = check_array("learned", learned, ("H", "W"), "fuse_depth")
    check_array("depth", depth, ("H", "W"), "fuse_depth", dims)
    check_array("sigma", sigma, ("H", "W"), "fuse_depth", dims)
    with np.errstate(invalid="ignore"):
        good = np.isfinite(learned) & (learned > 0)
    if not good.any():
        raise ValueError("fuse_depth: the learned depth has no positive finite pixel")
    learned = np.where(good, learned, np.median(learned[good])).astype(np.float32)
    log_l = np.log(learned)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.log(depth) - log_l
    ok = np.isfinite(sigma) & np.isfinite(r) & (np.abs(r) <= st.max_disagreement)
    w = np.where(ok, 1.0 / np.maximum(sigma, 1e-3) ** 2, 0.0).astype(np.float32)
    r = np.where(ok, r, 0.0).astype(np.float32)
    num, den = _layer_spread(r, w, log_l, st)
    # The spread is a Gaussian of unit mass: prior_points measurements of learned_sigma at a
    # pixel weigh as much as the prior there.
    prior = np.float32(st.prior_points / (st.learned_sigma**2 * 2.0 * np.pi * st.spread_px**2))
    correction = num / (den + prior)
    support = (den / (den + prior)).astype(np.float32)
    out = np.exp(log_l + correction).astype(np.float32)
    out = np.where(np.isfinite(out) & (out > 0), out, learned)
    return FusedDepth(out, support, float(np.mean(support > 0.5)), int(ok.sum()))


def fuse_frame(
    learned: np.ndarray,
    flow_cur_prev: np.ndarray,
    flow_prev_cur: np.ndarray,
    K: np.ndarray,
    T_prev_cur: np.ndarray | None,
    *,
    previous: FrameFusion | None = None,
    fallback_scale: float | None = None,
    settings: FusionSettings | None = None,
) -> FrameFusion:
    """One frame's fused depth from its learned depth, its flows to the previous frame and
    the pose between them (steps 1-5 of the module docstring).

    Args:
        learned: (h, w) positive learned depth of the current frame, any size (resized
            bilinearly to the working size), any units.
        flow_cur_prev: (H, W, 2) flow ``F(cur, prev)`` (the geometric stage's backward flow).
        flow_prev_cur: (H, W, 2) flow ``F(prev, cur)`` (its forward flow).
        K: (3, 3) intrinsics at the flows' resolution.
        T_prev_cur: (4, 4) points of the current camera into the previous one (the
            trajectory's step ``T_{t-1}_t``, in its units), or None where there is no pose
            (the first frame, a failed step): nothing is triangulated or carried.
        previous: the previous frame's :class:`FrameFusion`, whose measurements are carried
            into this frame (None: none).
        fallback_scale: the learned depth's factor where this frame has too few points (the
            last good frame's ``scale``).
    Returns:
        A :class:`FrameFusion` at the working size ``round(work_scale * (H, W))`` (resize it
        to the native size with :func:`resize_depth`): the learned depth times ``scale``
        where no measurement is near, positive and finite everywhere.
    """
    import cv2

    st = settings or FusionSettings()
    dims = check_array("flow_cur_prev", flow_cur_prev, ("H", "W", 2), "fuse_frame")
    check_array("flow_prev_cur", flow_prev_cur, ("H", "W", 2), "fuse_frame", dims)
    check_array("learned", learned, ("h", "w"), "fuse_frame")
    K = check_pinhole_K(K, "fuse_frame")
    h, w = max(8, round(dims["H"] * st.work_scale)), max(8, round(dims["W"] * st.work_scale))
    if (h, w) != (dims["H"], dims["W"]):
        f = w / dims["W"]
        flow_cur_prev, flow_prev_cur = (cv2.resize(x.astype(np.float32, copy=False), (w, h), interpolation=cv2.INTER_AREA) * np.float32(f)
                                        for x in (flow_cur_prev, flow_prev_cur))
        K = K.copy()
        K[0, 0], K[0, 2] = K[0, 0] * f, (K[0, 2] + 0.5) * f - 0.5
        K[1, 1], K[1, 2] = K[1, 1] * h / dims["H"], (K[1, 2] + 0.5) * h / dims["H"] - 0.5
        st = st.scaled(f)
        dims = {"H": h, "W": w}
    lp = resize_depth(learned, (h, w))
    none_d, none_s = np.full((h, w), np.nan, np.float32), np.full((h, w), np.inf, np.float32)
    d, s = none_d, none_s
    if T_prev_cur is not None:
        T = _check_T(T_prev_cur, "fuse_frame")
        tri = triangulate_flow(flow_cur_prev, flow_prev_cur, K, T)
        d, s = tri.depth, triangulation_confidence(tri, st)
    factor = frame_scale(lp, d, s, st)
    source = "frame"
    if factor is None:
        factor, source = (fallback_scale, "last") if fallback_scale is not None else (1.0, "none")
    scaled = lp * np.float32(factor)
    plane = None
    if np.isfinite(s).any():
        v, u = np.nonzero(np.isfinite(s))
        sel = (v > K[1, 2] + st.road_below_centre * h) & (np.abs(u - K[0, 2]) < st.road_half_width * w)
        rays_z = d[v[sel], u[sel]].astype(np.float64)
        X = np.stack([(u[sel] - K[0, 2]) / K[0, 0] * rays_z, (v[sel] - K[1, 2]) / K[1, 1] * rays_z, rays_z], axis=1)
        plane = fit_ground_plane(X)
    if previous is not None and T_prev_cur is not None:
        check_array("previous.measured", previous.measured, ("H", "W"), "fuse_frame", dims)
        dq, sq = propagate_depth(previous.measured, previous.measured_sigma, flow_cur_prev, K, np.linalg.inv(T),
                                 process_sigma=st.process_sigma)
        with np.errstate(invalid="ignore", divide="ignore"):
            # A carried measurement the new one (or the learned depth) contradicts is dropped.
            bad = np.isfinite(s) & (np.abs(np.log(dq / d)) > 3.0 * np.hypot(s, sq))
            bad |= ~(np.abs(np.log(dq / scaled)) <= st.max_disagreement)
        d, s = combine_measurements([d, dq], [s, np.where(bad, np.inf, sq).astype(np.float32)])
    measured, measured_sigma = d, s
    if plane is not None:
        zp = ground_depth(plane, K, (h, w), max_depth=st.plane_max_heights * plane.height)
        with np.errstate(invalid="ignore", divide="ignore"):
            near = np.abs(np.log(zp / scaled)) < st.plane_gate
            # ... and where the learned depth falls down the image as a road does (a car, a
            # wall, a pole keep their depth down a column): d log z / dv of both, per row.
            slope_l = np.gradient(np.log(scaled), axis=0)
            slope_p = np.gradient(np.log(zp), axis=0)
            near &= slope_l <= st.plane_min_slope * slope_p
        d, s = combine_measurements([d, zp], [s, np.where(near, np.float32(st.plane_sigma), np.inf).astype(np.float32)])
    fused = fuse_depth(scaled, d, s, st)
    return FrameFusion(fused.depth, fused.support, fused.coverage, fused.points, float(factor), source, measured,
                       measured_sigma, plane)
