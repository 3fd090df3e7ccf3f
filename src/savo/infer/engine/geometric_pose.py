"""The geometric pose stage of the online engine: rotation and direction from the essential
matrix of a dense optical flow, the step's length from the learned depth.

Per frame pair (``prev``, ``new``), in two halves so that the first can run beside the
networks (:class:`savo.infer.engine.odometry.Odometry` puts it on a second thread):

1. :meth:`GeometricPose.observe` (no depth needed): both grey frames at the geometry
   resolution (``scale`` of the native size; the networks' 64x192 is too coarse, a 0.3 deg
   yaw moves it about 0.6 px), DIS flow forward and backward, the grid points whose flow is
   forward-backward consistent (:func:`savo.geometry.two_view.flow_correspondences`), and
   the essential matrix with cheirality (:func:`savo.geometry.two_view.essential_pose`).
2. :meth:`GeometricPose.decide` (with the new frame's predicted depth and the network's
   pose): the inliers triangulated with a unit baseline give a depth per point; the median
   ratio of the predicted depth to it is the step's length in the depth's units. The two
   pairs around a frame both triangulate it, so their depths' ratio carries the length from
   one step to the next (the relative scale of monocular VO); the depth's length pulls the
   carried one with the weight ``length_anchor`` (in log space), so the whole trajectory
   keeps the learned depth's scale without taking its frame-to-frame wobble.

**Metric scale** (``camera_height`` H metres): :meth:`GeometricPose.track_road` follows the
road in front of the car with a finer flow of its own, on the caller's thread while
:meth:`observe` runs on the worker (:class:`savo.infer.engine.road_scale.RoadScale`), and
:meth:`decide` triangulates it with the pair's unit-length pose and takes the step's length
in metres from the road's height.

Each frame gets one source (:attr:`GeometricStep.source`):

- ``stationary``: the median flow is below ``stationary_px``: identity (no translation, no drift);
- ``rotation``: the flow left after taking out the best pure rotation of the rays is below
  ``rotation_only_px``: that rotation with no translation (the essential matrix of a pure
  rotation is degenerate and its translation direction not observable);
- ``geometric``: the essential-matrix rotation and direction, the length from the depth
  (``network`` length where too few points triangulate: :attr:`GeometricStep.length_source`);
- ``fallback:REASON``: the geometry is not trusted for this pair and the network's pose
  (PoseMaskNet) is used: ``few_points`` (too few consistent correspondences: a textureless
  or blurred frame), ``no_essential`` (no model found), ``low_inliers`` (the essential
  matrix explains too few of them: a scene dominated by a moving object), ``rotation_jump``
  (the rotation differs from the last geometric step's by more than a vehicle or a hand
  turns in one frame: a single-frame failure must not cost the drive), ``no_intrinsics``.

Nothing here returns NaN: every non-finite intermediate is a fallback.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from savo.geometry import resize_intrinsics
from savo.geometry.two_view import (
    Triangulation,
    TwoViewPose,
    flow_correspondences,
    rotation_angle_deg,
    rotation_or_essential,
    triangulate_depth,
)
from savo.infer.engine.known_flows import KnownFlows
from savo.infer.engine.road_scale import DIS_PRESETS, RoadScale, RoadTrack, dis_flow

__all__ = ["GeometricPoseSettings", "GeometricPose", "GeometricStep", "TwoViewObservation", "POSE_MODES", "FINE_FLOW", "geometry_hw",
           "texture_gradient", "PairMeasurement", "measure_pair", "pair_flows"]

log = logging.getLogger(__name__)

#: ``pose`` values of the engine: where each step's pose comes from.
POSE_MODES = ("geometric", "network")
#: The :class:`GeometricPoseSettings` changes of ``savo infer --fine-flow``: the pair flows down
#: to the geometry resolution's own pixels, without the variational refinement (which adds
#: nothing there and costs a third of the flow); and half the length anchor, because the
#: relative lengths carried from pair to pair are about half as noisy on that flow (their log
#: error a step 0.0041 against 0.0091 on seq 06, 0.0087 against 0.0146 on 07), and the weight
#: the noisier depth's length deserves scales with that noise (a random walk's steady-state gain).
FINE_FLOW = {"flow_finest_scale": 0, "flow_variational_iterations": 0, "length_anchor": 0.015}


@dataclass(frozen=True)
class GeometricPoseSettings:
    """Settings of the geometric stage (pixels are at the geometry resolution).

    Attributes:
        scale: geometry resolution as a fraction of the native frame (0.4: 490x148 for KITTI,
            the finest that keeps the default path at 30 frames/s on a 2-core CPU),
            but never narrower than ``min_width`` pixels (nor wider than the frame).
        min_width: the narrowest geometry image (a small frame is used at its own size).
        flow_preset: the OpenCV DIS preset of both flows (forward and backward).
        flow_finest_scale, flow_variational_iterations: None (default): the preset's own
            (``medium``: down to pyramid level 1, half the geometry resolution, with 5
            iterations of variational refinement). :data:`FINE_FLOW` (``savo infer
            --fine-flow``) takes them down to level 0 without the refinement: on real KITTI
            better depth and rotations at about twice the stage's time, which breaks the
            default path's speed bound (docs/experiments/real_video.md, "The pair flows down
            to the finest level"): for recorded video, where time matters less.
        grid_step: spacing of the correspondence grid.
        max_fb_error_px: forward-backward consistency bound of a correspondence.
        threshold_px: epipolar inlier threshold of the essential matrix.
        min_gradient: a grid point takes part only where the previous image's gradient
            (Sobel, grey levels a pixel) is at least this: flat regions have no flow to trust.
        min_points: fewer consistent correspondences: ``fallback:few_points``.
        min_inlier_ratio: a smaller share of inliers: ``fallback:low_inliers``.
        stationary_px: median flow below this: ``stationary``.
        rotation_only_px: median flow without the rotation below this: ``rotation``.
        max_rotation_jump_deg: rotation further than this from the last geometric step's:
            ``fallback:rotation_jump`` (10 Hz driving turns about 3 deg a frame at most).
        min_parallax_deg: correspondences whose rays meet at a smaller angle do not vote on
            the step's length (their triangulated depth is noise).
        min_length_points: fewer voting points: the network's step length.
        road_below_centre, road_half_width: the road crop of the metric scale, in fractions
            of the native image: rows from ``cy + road_below_centre * h`` down, columns
            within ``road_half_width * w`` of ``cx``.
        road_grid_step: grid spacing of the road correspondences (native pixels).
        road_width: the road crop's flow runs at this width in pixels (the native crop where
            that is narrower), down to its finest pyramid level: KITTI's 613-pixel crop at 400
            gives path lengths within 2 % of the native flow's at a quarter of its time
            (docs/experiments/real_video.md, "Metres at full speed"); a width in pixels keeps
            the road's flow, and the smoothing of its large near flow, alike on cameras of
            any resolution.
        road_epipolar_px: a road correspondence further than this (native pixels) from its
            epipolar line under the pair's pose does not vote on the road's height.
        length_anchor: weight of the depth's length of each step against the length carried
            over from the previous step by the relative scale of the two pairs (see
            :meth:`GeometricPose.decide`): 1 takes each step's length from the depth alone; a
            small weight lets the depth set the scale over about ``1 / length_anchor`` frames
            while the two-view geometry carries it from frame to frame (the depth's own
            scale wanders from frame to frame on real video).
    """

    scale: float = 0.4
    min_width: int = 320
    flow_preset: str = "medium"
    flow_finest_scale: int | None = None
    flow_variational_iterations: int | None = None
    grid_step: int = 4
    max_fb_error_px: float = 1.0
    threshold_px: float = 0.5
    min_gradient: float = 2.0
    min_points: int = 200
    min_inlier_ratio: float = 0.5
    stationary_px: float = 0.5
    rotation_only_px: float = 0.3
    max_rotation_jump_deg: float = 5.0
    min_parallax_deg: float = 0.1
    min_length_points: int = 30
    road_below_centre: float = 0.12
    road_half_width: float = 0.25
    road_grid_step: int = 8
    road_width: int = 400
    road_epipolar_px: float = 1.0
    length_anchor: float = 0.03

    def __post_init__(self):
        if not 0.05 <= self.scale <= 1.0:
            raise ValueError(f"geometry scale must be in [0.05, 1], got {self.scale}")
        if self.road_width < 16:
            raise ValueError(f"road_width must be at least 16 pixels, got {self.road_width}")
        if self.flow_preset not in DIS_PRESETS:
            raise ValueError(f"flow_preset must be one of {', '.join(DIS_PRESETS)}, got {self.flow_preset!r}")
        for name in ("flow_finest_scale", "flow_variational_iterations"):
            if getattr(self, name) is not None and getattr(self, name) < 0:
                raise ValueError(f"{name} must be None or >= 0, got {getattr(self, name)}")

    @property
    def preset_flow(self) -> bool:
        """Whether the pair flows are the preset's own (those the self-calibration's warm-up
        computes, and so may hand on: :class:`~savo.infer.engine.known_flows.KnownFlows`)."""
        return self.flow_finest_scale is None and self.flow_variational_iterations is None

    def pair_flow(self):
        """A DIS instance of the stage's pair flows (one per direction: an instance keeps
        state between calls)."""
        return dis_flow(self.flow_preset, finest_scale=self.flow_finest_scale,
                        variational_iterations=self.flow_variational_iterations)


@dataclass
class TwoViewObservation:
    """What :meth:`GeometricPose.observe` found in one pair (geometry-resolution pixels)."""

    p_prev: np.ndarray  # (N, 2) consistent correspondences in the previous frame
    p_new: np.ndarray  # (N, 2) and in the new frame
    median_flow_px: float
    pose: TwoViewPose | None  # None: no essential matrix (or too few points to try, or a pure rotation)
    ms: float  # wall time of observe
    relative_length: float | None = None  # this step's length over the previous pair's (shared frame's depths)
    rotation_only: np.ndarray | None = None  # T_prev_new of a pure rotation (no parallax left without it)
    inliers_3d: Triangulation | None = None  # the pose's inliers triangulated with its unit step
    flows: tuple[np.ndarray, np.ndarray] | None = None  # (F(prev, new), F(new, prev)), (H, W, 2) DIS: the depth stage's
    gradient_prev: np.ndarray | None = None  # (H, W) texture gradient of the previous frame: the calibration check's
    gradient: np.ndarray | None = None  # (H, W) the new frame's: where the self-calibration's reverse windows start


@dataclass
class GeometricStep:
    """The stage's answer for one pair.

    Attributes:
        T_prev_new: (4, 4) float64 ``T_{t-1}_t``, translation in the depth's units.
        source: ``geometric`` | ``stationary`` | ``rotation`` | ``fallback:REASON``.
        inliers: inliers of the essential matrix (0 where none was found).
        length_source: ``depth`` (triangulated against the learned depth), ``network``
            (the network's step length), ``none`` (no translation).
    """

    T_prev_new: np.ndarray
    source: str
    inliers: int
    length_source: str


def geometry_hw(native_hw: tuple[int, int], settings: GeometricPoseSettings) -> tuple[int, int]:
    """(h, w) of the geometry resolution of (h0, w0) native frames: ``settings.scale`` of them,
    but at least ``min_width`` wide (at most the native size), at least 8 pixels a side."""
    h0, w0 = int(native_hw[0]), int(native_hw[1])
    scale = min(1.0, max(settings.scale, settings.min_width / w0))
    return max(8, round(h0 * scale)), max(8, round(w0 * scale))


def texture_gradient(image: np.ndarray) -> np.ndarray:
    """(H, W) float32 gradient magnitude of a grey image (Sobel, in grey levels a pixel): where
    it is below ``min_gradient`` the image has no texture for a flow to follow."""
    import cv2

    gx = cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(image, cv2.CV_32F, 0, 1, ksize=3)
    return cv2.magnitude(gx, gy) / 8.0


def pair_flows(forward_dis, backward_dis, prev: np.ndarray, grey: np.ndarray,
               initial: tuple[np.ndarray, np.ndarray] | None = None, worker=None) -> tuple[np.ndarray, np.ndarray]:
    """The (forward ``F(prev, grey)``, backward ``F(grey, prev)``) DIS flows of two (H, W)
    uint8 grey frames, each (H, W, 2) float32, started from ``initial`` (the last pair's
    (forward, backward) flows of the same stream) where given, else from zero.

    Why the last pair's: DIS refines coarse to fine from its start, and from zero it reads a
    large flow short where the flow changes fast across the image: the near road's, at the
    bottom rows (KITTI 06, 490x148: 0.67 of the true flow in the last 2 rows and 0.82 at
    12-16 rows from the edge; started from the last pair's, 0.87 and 0.98). A short flow
    puts the road too far in the triangulation and carries the depth too near. Consecutive
    pairs of a video move alike, so the last pair's flow starts near the answer.
    (docs/experiments/real_video.md, "The pair flows started from the last pair's".)
    ``worker``: a :class:`~savo.infer.engine.threads.Worker` computes the backward flow beside
    the forward one (OpenCV releases the GIL; the same arrays as one after the other).
    """
    # DIS writes its result into the array it starts from: copies, the last pair's stay as they are.
    f0, b0 = (None, None) if initial is None else (initial[0].copy(), initial[1].copy())
    if worker is None:
        return forward_dis.calc(prev, grey, f0), backward_dis.calc(grey, prev, b0)
    backward = worker.submit(backward_dis.calc, grey, prev, b0)
    return forward_dis.calc(prev, grey, f0), backward.result()


@dataclass
class PairMeasurement:
    """What :func:`measure_pair` found between two frames (pixels at the geometry resolution)."""

    p_prev: np.ndarray  # (N, 2) forward-backward consistent textured grid points of the first frame
    p_new: np.ndarray  # (N, 2) and where the flow takes them in the second
    median_flow_px: float
    rotation: np.ndarray | None  # (4, 4) T_prev_new of a pure rotation (no parallax left without it)
    pose: TwoViewPose | None  # the essential matrix's pose where there is parallax
    flows: tuple[np.ndarray, np.ndarray]  # (forward, backward) DIS flows


def measure_pair(prev: np.ndarray, grey: np.ndarray, prev_gradient: np.ndarray, gradient: np.ndarray,
                 forward_dis, backward_dis, K: np.ndarray, settings,
                 flows: tuple[np.ndarray, np.ndarray] | None = None,
                 initial: tuple[np.ndarray, np.ndarray] | None = None) -> PairMeasurement:
    """The two-view measurement of the geometric stage and of the keyframe refinement: DIS
    forward and backward (``forward_dis`` / ``backward_dis``) of two (H, W) uint8 grey frames,
    the consistent grid points where both frames have texture (``prev_gradient`` /
    ``gradient``: :func:`texture_gradient`), and, with ``min_points`` of them moving by
    ``stationary_px`` (median), a pure rotation where its derotated parallax is below
    ``rotation_only_px``, else the essential matrix (``threshold_px``). ``settings``: any with
    those fields and ``grid_step``, ``max_fb_error_px``, ``min_gradient``
    (:class:`GeometricPoseSettings`, :class:`~savo.infer.engine.refinement.RefinementSettings`).
    ``flows``: the pair's (forward, backward) DIS flows where they are known already
    (:class:`~savo.infer.engine.known_flows.KnownFlows`): the same arrays, not computed again;
    else ``initial``: the flows DIS starts from (:func:`pair_flows`)."""
    st = settings
    if flows is None:
        flows = pair_flows(forward_dis, backward_dis, prev, grey, initial)
    forward, backward = flows
    p_prev, p_new = flow_correspondences(forward, backward, step=st.grid_step, max_fb_error=st.max_fb_error_px)
    keep = np.ones(len(p_prev), dtype=bool)
    for g, p in ((prev_gradient, p_prev), (gradient, p_new)):
        cols, rows = np.rint(p[:, 0]).astype(np.int64), np.rint(p[:, 1]).astype(np.int64)
        keep &= g[rows, cols] >= st.min_gradient
    p_prev, p_new = p_prev[keep], p_new[keep]
    median = float(np.median(np.linalg.norm(p_new - p_prev, axis=1))) if len(p_prev) else 0.0
    pose = rotation = None
    if len(p_prev) >= st.min_points and median >= st.stationary_px:
        motion = rotation_or_essential(p_prev, p_new, K, rotation_only_px=st.rotation_only_px, threshold_px=st.threshold_px)
        rotation, pose = (motion.rotation, None) if motion.pure else (None, motion.pose)
    return PairMeasurement(p_prev, p_new, median, rotation, pose, (forward, backward))


class GeometricPose:
    """The stateful geometric stage of one stream (the previous frame, the last accepted step).

    Args:
        K_native: (3, 3) intrinsics of the native frames.
        native_hw: (h, w) of the native frames.
        settings: :class:`GeometricPoseSettings`.
        camera_height: metres above the road: the steps come out in metres (None: in the
            depth's units).
        known_flows: the flows of pairs computed before (the self-calibration's warm-up over
            the same frames): :meth:`observe` takes them instead of computing them.

    Each pair's flows start from the last pair's (:func:`pair_flows`) where that pair
    measured a motion (an essential matrix or a rotation): after a standstill, a pair with
    too few points or :meth:`reset` they start from zero.
    """

    def __init__(
        self,
        K_native: np.ndarray,
        native_hw: tuple[int, int],
        settings: GeometricPoseSettings | None = None,
        camera_height: float | None = None,
        known_flows: KnownFlows | None = None,
    ):
        self.settings = st = settings or GeometricPoseSettings()
        if camera_height is not None and not (np.isfinite(camera_height) and camera_height > 0):
            raise ValueError(f"camera_height must be a positive number of metres, got {camera_height}")
        self.camera_height = camera_height
        h0, w0 = int(native_hw[0]), int(native_hw[1])
        self.geometry_hw = geometry_hw((h0, w0), st)
        self.K_native = np.asarray(K_native, dtype=np.float64)
        self.K = np.asarray(resize_intrinsics(self.K_native, (h0, w0), self.geometry_hw))
        self.road = None if camera_height is None else RoadScale(self.K_native, (h0, w0), st, camera_height)
        self.known_flows = known_flows
        self.reset()

    def reset(self) -> None:
        # One DIS instance per direction: observe() runs on one thread at a time. New ones: an
        # instance that started from a given flow keeps some of it (its next flow from zero
        # differs from a new instance's), and a stream after reset() must repeat the first.
        self._forward, self._backward = self.settings.pair_flow(), self.settings.pair_flow()
        self._prev: np.ndarray | None = None
        self._prev_gradient: np.ndarray | None = None  # the previous frame's, for the texture test
        self._last_rotation: np.ndarray | None = None
        self._prev_backward: np.ndarray | None = None  # F(t -> t-1) of the last pair
        self._start_flows: tuple[np.ndarray, np.ndarray] | None = None  # where the next pair's flows start
        self._prev_pair: np.ndarray | None = None  # its T_prev_new (unit translation), None without one
        self._last_length: float | None = None  # the last geometric step's length (depth units)
        if self.road is not None:
            self.road.reset()

    @property
    def metric_factor(self) -> float | None:
        """Metres per depth unit (the median over the steps with a road fit), None before the
        first such step or without ``camera_height``."""
        return None if self.road is None else self.road.metric_factor

    def shrink(self, grey_native: np.ndarray) -> np.ndarray:
        """(h0, w0) uint8 grey -> the geometry resolution (area interpolation)."""
        import cv2

        h, w = self.geometry_hw
        if grey_native.shape == (h, w):
            return grey_native
        return cv2.resize(grey_native, (w, h), interpolation=cv2.INTER_AREA)

    def observe(self, grey_native: np.ndarray) -> TwoViewObservation | None:
        """Flow and essential matrix of (previous frame, this frame); None for the first frame."""
        t0 = time.perf_counter()
        grey = self.shrink(grey_native)
        prev, self._prev = self._prev, grey
        gradient = texture_gradient(grey)
        prev_gradient, self._prev_gradient = self._prev_gradient, gradient
        if prev is None:
            return None
        known = None if self.known_flows is None else self.known_flows.take(prev, grey)
        m = measure_pair(prev, grey, prev_gradient, gradient, self._forward, self._backward, self.K, self.settings, known,
                         self._start_flows)
        self._start_flows = m.flows if (m.pose is not None or m.rotation is not None) else None
        p_prev, p_new, pose = m.p_prev, m.p_new, m.pose
        relative = tri = None
        if pose is not None:
            tri = triangulate_depth(p_prev[pose.inliers], p_new[pose.inliers], self.K, pose.T_prev_new)
            if self._prev_pair is not None:
                relative = self._relative_length(p_prev[pose.inliers], tri)
        self._prev_backward, self._prev_pair = m.flows[1], None if pose is None else pose.T_prev_new
        ms = 1000.0 * (time.perf_counter() - t0)
        return TwoViewObservation(p_prev, p_new, m.median_flow_px, pose, ms, relative, m.rotation, tri, m.flows,
                                  prev_gradient, gradient)

    def track_road(self, grey_native: np.ndarray) -> RoadTrack | None:
        """The road's flow from the previous frame to this (h0, w0) uint8 grey frame (None for
        the first frame or without ``camera_height``): independent of :meth:`observe`, so it
        runs on another thread beside it; :meth:`decide` takes it."""
        return None if self.road is None else self.road.track(grey_native)

    def _relative_length(self, p_prev: np.ndarray, here: Triangulation) -> float | None:
        """This pair's step length over the previous pair's: both triangulate the frame they
        share (this pair's previous, that pair's new frame) at this pair's grid points
        ``p_prev`` (``here``: this pair's triangulation of them), the previous pair through
        its backward flow; one scene, so the depths' ratio is the steps' ratio."""
        st = self.settings
        cols, rows = p_prev[:, 0].astype(np.int64), p_prev[:, 1].astype(np.int64)  # grid points: integers
        before = p_prev + self._prev_backward[rows, cols].astype(np.float64)
        there = triangulate_depth(before, p_prev, self.K, self._prev_pair)
        ratio = there.depth_new / here.depth_prev
        good = (
            np.isfinite(ratio) & (ratio > 0)
            & (here.parallax_deg >= st.min_parallax_deg) & (there.parallax_deg >= st.min_parallax_deg)
        )
        return float(np.median(ratio[good])) if good.sum() >= st.min_length_points else None

    def step_length(self, obs: TwoViewObservation, depth_new: np.ndarray) -> float | None:
        """The step's length in the units of ``depth_new`` ((h, w) predicted depth of the new
        frame at any resolution), or None where too few inliers triangulate."""
        import cv2

        st = self.settings
        inl = obs.pose.inliers
        tri = obs.inliers_3d
        z_tri = tri.depth_new
        good = np.isfinite(z_tri) & (tri.parallax_deg >= st.min_parallax_deg)
        if good.sum() < st.min_length_points:
            return None
        # Geometry pixels -> depth-map pixels (same field of view, pixel centres at integers).
        h, w = self.geometry_hw
        dh, dw = depth_new.shape
        uv = obs.p_new[inl][good]
        u = ((uv[:, 0] + 0.5) * dw / w - 0.5).astype(np.float32)
        v = ((uv[:, 1] + 0.5) * dh / h - 0.5).astype(np.float32)
        z_pred = cv2.remap(np.ascontiguousarray(depth_new, dtype=np.float32), u[:, None], v[:, None], cv2.INTER_LINEAR)[:, 0]
        ratio = z_pred / z_tri[good]
        ratio = ratio[np.isfinite(ratio) & (ratio > 0)]
        if len(ratio) < st.min_length_points:
            return None
        return float(np.median(ratio))

    def decide(
        self, obs: TwoViewObservation, depth_new: np.ndarray, network_T: np.ndarray, road: RoadTrack | None = None
    ) -> GeometricStep:
        """The pose of the pair from ``obs``, the new frame's predicted ``depth_new``, the
        network's ``network_T`` ((4, 4) ``T_{t-1}_t`` in the depth's units, the fallback) and,
        with ``camera_height``, the pair's ``road`` (:meth:`track_road`; None: no road fit)."""
        st = self.settings

        def fallback(reason: str, inliers: int = 0) -> GeometricStep:
            self._last_length = None
            T_net = np.array(network_T, dtype=np.float64)
            factor = self.metric_factor
            if factor is not None:  # the network's step in the trajectory's metres, as the steps around it
                T_net[:3, 3] *= factor
            return GeometricStep(T_net, f"fallback:{reason}", inliers, "network")

        if obs.median_flow_px < st.stationary_px and len(obs.p_prev) >= st.min_points:
            self._last_length = None
            return GeometricStep(np.eye(4), "stationary", 0, "none")
        if len(obs.p_prev) < st.min_points:
            return fallback("few_points")
        if obs.rotation_only is not None:
            self._last_length = None
            self._last_rotation = obs.rotation_only[:3, :3].copy()
            return GeometricStep(obs.rotation_only.copy(), "rotation", len(obs.p_prev), "none")
        if obs.pose is None:
            return fallback("no_essential")
        n = obs.pose.n_inliers
        if n < st.min_inlier_ratio * len(obs.p_prev):
            return fallback("low_inliers", n)
        T = obs.pose.T_prev_new.copy()
        if self._last_rotation is not None:
            jump = rotation_angle_deg(T[:3, :3] @ self._last_rotation.T)
            if jump > st.max_rotation_jump_deg:
                return fallback("rotation_jump", n)
        self._last_rotation = T[:3, :3].copy()
        length, length_source = self._length(self.step_length(obs, depth_new), obs.relative_length)
        if length is None:
            length, length_source = float(np.linalg.norm(np.asarray(network_T)[:3, 3])), "network"
        self._last_length = length
        if self.camera_height is not None:
            road_m = None if road is None else self.road.step_metres(road, obs.pose.T_prev_new)
            length, length_source = self.road.metric_length(length, length_source, road_m)
        T[:3, 3] *= length
        if not np.all(np.isfinite(T)):
            return fallback("no_essential", n)
        return GeometricStep(T, "geometric", n, length_source)

    def _length(self, from_depth: float | None, relative: float | None) -> tuple[float | None, str]:
        """The step's length in depth units and where it came from: the previous step's length
        times the relative scale of the two pairs, pulled towards the depth's length with the
        weight ``length_anchor`` in log space (``depth``); the carried length alone where the
        depth gives none (``relative``); the depth's alone where nothing is carried over."""
        carried = None if self._last_length is None or relative is None else self._last_length * relative
        if from_depth is None:
            return carried, "relative"
        if carried is None or not carried > 0:
            return from_depth, "depth"
        a = self.settings.length_anchor
        return float(np.exp((1.0 - a) * np.log(carried) + a * np.log(from_depth))), "depth"
