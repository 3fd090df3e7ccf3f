"""The keyframe refinement of the geometric trajectory (issue 49): every ``gap`` frames, the
rotation from the last keyframe to this frame measured again with a finer flow, and the
online steps between them corrected to it (:func:`savo.geometry.keyframes.spread_rotation`).

Why (docs/experiments/real_video.md, "Drift on long drives"): the drift of the geometric
trajectory over a long drive is a *bias* of the per-step rotation (seq 07: pitch +0.005 deg
a step driving forwards, -0.010 deg driving backwards), and it comes from the flow: DIS
``medium`` stops one pyramid level above the image it is given (its finest scale is 1), so
at the geometry resolution (0.4 of the native size) the pose flow is a 0.2-scale flow. A
bundle adjustment over tracks of that flow (windows of 3-5 frames, Huber, the inverse
depths eliminated) kept the bias (r_err 0.50-0.64 deg/100 m against the online 0.59); the
same DIS down to the geometry image's own pixels (``finest_scale`` 0) removed most of it
(two-view r_err 0.29), and measured between keyframes three frames apart, 0.25 (07) and
0.19 (06). That flow costs about three times the pose flow (four times the pixels), so it
runs on keyframes only (every third frame), on the geometry thread after the pose flow.

Per keyframe (:meth:`KeyframeRefinement.observe`, on the worker thread): DIS forward and
backward between the last keyframe and this frame at the geometry resolution, the
forward-backward consistent textured grid points, and their rotation: the essential
matrix's, a pure rotation's where no parallax is left (the stage's own test), none at a
standstill. :meth:`KeyframeRefinement.close` (caller's thread, with the online steps since
the last keyframe) spreads that rotation over the steps and keeps the online steps (and
counts why) where:

- ``stationary``: the keyframe pair's median flow is below ``stationary_px`` (a standstill:
  nothing to measure; the steps' lengths are never touched, so the scale cannot collapse);
- ``no_pose``: too few points, or no essential matrix;
- ``large_correction``: the correction is above ``max_correction_deg`` (a failed pair, not a
  bias: the bias is thousandths of a degree a step);
- ``worse``: the corrected stretch explains the keyframe pair's correspondences no better
  than the online one (robust epipolar cost, truncated at ``threshold_px``).

The online trajectory is never changed: the refined one is written beside it.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from savo.geometry.keyframes import chain, spread_rotation
from savo.geometry.two_view import derotated_parallax, epipolar_distance, rotation_angle_deg
from savo.infer.engine.geometric_pose import measure_pair
from savo.infer.engine.road_scale import dis_flow

__all__ = ["RefinementSettings", "KeyframeRefinement", "KeyframePair", "REFINE_OUTCOMES"]

#: Outcomes of one keyframe stretch (:attr:`KeyframeRefinement.counts`).
REFINE_OUTCOMES = ("refined", "stationary", "no_pose", "large_correction", "worse")


@dataclass(frozen=True)
class RefinementSettings:
    """Settings of the keyframe refinement (pixels at the geometry resolution).

    Attributes:
        gap: frames from one keyframe to the next (3: measured against 2 and 4,
            docs/experiments/real_video.md, "Drift on long drives").
        flow_preset: DIS preset of the keyframe flows.
        finest_scale: DIS's finest pyramid level (0: the geometry image's own pixels).
        refinement_iterations: DIS's variational refinement iterations (the preset's 5
            cost a third of the flow and gave no better rotations on 06 / 07).
        grid_step, max_fb_error_px, min_gradient, threshold_px, min_points, stationary_px,
            rotation_only_px: as :class:`~savo.infer.engine.geometric_pose.GeometricPoseSettings`.
        max_correction_deg: a larger correction of a stretch's rotation is a failed pair.
    """

    gap: int = 3
    flow_preset: str = "medium"
    finest_scale: int = 0
    grid_step: int = 4
    max_fb_error_px: float = 1.0
    min_gradient: float = 2.0
    threshold_px: float = 0.5
    min_points: int = 200
    stationary_px: float = 0.5
    rotation_only_px: float = 0.3
    max_correction_deg: float = 0.5
    refinement_iterations: int = 0

    def __post_init__(self):
        if self.gap < 1:
            raise ValueError(f"gap must be at least 1 frame, got {self.gap}")
        if not self.max_correction_deg > 0:
            raise ValueError(f"max_correction_deg must be positive, got {self.max_correction_deg}")


@dataclass
class KeyframePair:
    """What :meth:`KeyframeRefinement.observe` found between two keyframes."""

    p_prev: np.ndarray  # (N, 2) consistent textured grid points in the last keyframe
    p_new: np.ndarray  # (N, 2) and in this one
    median_flow_px: float
    T_prev_new: np.ndarray | None  # (4, 4) keyframe-to-keyframe pose (unit or no translation), None: not measured
    ms: float


class KeyframeRefinement:
    """The refinement of one stream (the last keyframe, the outcome counts).

    Args:
        K: (3, 3) intrinsics at the geometry resolution.
        settings: :class:`RefinementSettings`.
    """

    def __init__(self, K: np.ndarray, settings: RefinementSettings | None = None):
        self.settings = st = settings or RefinementSettings()
        self.K = np.asarray(K, dtype=np.float64)
        self._forward, self._backward = (dis_flow(st.flow_preset, finest_scale=st.finest_scale,
                                                  variational_iterations=st.refinement_iterations) for _ in range(2))
        self.counts: Counter = Counter()
        self.reset()

    def reset(self) -> None:
        self._key: np.ndarray | None = None  # the last keyframe (worker thread)
        self._key_gradient: np.ndarray | None = None
        self._since: int | None = None  # frames since the last keyframe (caller's thread); None: none yet

    def tick(self) -> bool:
        """Count a frame (caller's thread); True where it is a keyframe (the stream's first
        frame, then every ``gap`` frames): give it to :meth:`observe`."""
        self._since = 0 if self._since is None else self._since + 1
        if self._since == 0 or self._since >= self.settings.gap:
            self._since = 0
            return True
        return False

    def observe(self, grey: np.ndarray, gradient: np.ndarray) -> KeyframePair | None:
        """A keyframe (:meth:`tick`): (H, W) uint8 grey at the geometry resolution and its
        texture gradient (:func:`~savo.infer.engine.geometric_pose.texture_gradient`); the
        pair's measurement from the last keyframe, None for the first."""
        key, key_gradient = self._key, self._key_gradient
        self._key, self._key_gradient = grey, gradient
        if key is None:
            return None
        t0 = time.perf_counter()
        m = measure_pair(key, grey, key_gradient, gradient, self._forward, self._backward, self.K, self.settings)
        T = m.rotation if m.rotation is not None else None if m.pose is None else m.pose.T_prev_new
        return KeyframePair(m.p_prev, m.p_new, m.median_flow_px, T, 1000.0 * (time.perf_counter() - t0))

    def close(self, steps: np.ndarray, pair: KeyframePair) -> tuple[np.ndarray, str]:
        """The (k, 4, 4) online steps from the last keyframe to this one, refined by the
        keyframe ``pair``, and the outcome (:data:`REFINE_OUTCOMES`; the steps unchanged
        unless ``refined``)."""
        steps = np.asarray(steps, dtype=np.float64)
        outcome = self._outcome(steps, pair)
        self.counts[outcome[1]] += 1
        return outcome

    def _outcome(self, steps: np.ndarray, pair: KeyframePair) -> tuple[np.ndarray, str]:
        st = self.settings
        if pair.median_flow_px < st.stationary_px and len(pair.p_prev) >= st.min_points:
            return steps, "stationary"
        if pair.T_prev_new is None:
            return steps, "no_pose"
        online = chain(steps)
        if rotation_angle_deg(online[:3, :3].T @ pair.T_prev_new[:3, :3]) > st.max_correction_deg:
            return steps, "large_correction"
        refined = spread_rotation(steps, pair.T_prev_new[:3, :3])
        if not np.all(np.isfinite(refined)):
            return steps, "worse"
        if self._cost(chain(refined)[:3, :3], pair) > self._cost(online[:3, :3], pair):
            return steps, "worse"
        return refined, "refined"

    def _cost(self, R: np.ndarray, pair: KeyframePair) -> float:
        """Robust cost of a stretch's rotation ``R`` (``R_prev_new``) on the pair's
        correspondences: the mean squared epipolar distance (truncated at ``threshold_px``)
        with the translation direction that fits them best under ``R`` (the rotation and
        the direction trade against each other, so a rotation is judged with its own best
        direction); for a pair measured as a pure rotation, the derotated parallax."""
        h = self.settings.threshold_px
        T = np.eye(4)
        T[:3, :3] = R
        if np.linalg.norm(pair.T_prev_new[:3, 3]) < 1e-12:
            d = derotated_parallax(pair.p_prev, pair.p_new, self.K, T)
        else:
            K_inv = np.linalg.inv(self.K)
            m_prev = np.concatenate([pair.p_prev, np.ones((len(pair.p_prev), 1))], axis=1) @ K_inv.T
            m_new = np.concatenate([pair.p_new, np.ones((len(pair.p_new), 1))], axis=1) @ K_inv.T
            a = np.cross(m_new @ R.T, m_prev)  # t . a_i = m_prev^T [t]x R m_new: zero on the epipolar line
            use = np.ones(len(a), dtype=bool)
            for _ in range(2):  # the direction from all points, then from those it explains
                if use.sum() < 8:
                    return math.inf
                T[:3, 3] = np.linalg.svd(a[use] / np.linalg.norm(a[use], axis=1, keepdims=True), full_matrices=False)[2][-1]
                d = epipolar_distance(pair.p_prev, pair.p_new, self.K, T)
                use = np.isfinite(d) & (d < h)
        d = np.where(np.isfinite(d), d, h)
        return float(np.mean(np.minimum(d, h) ** 2))
