"""Self-calibration: the focal length (and where the video shows it, the principal point) of a
camera from its own video, by bundle adjustment of flow tracks over short windows of frames.

Method (chosen by measurement on real KITTI frames, see docs/experiments/real_video.md,
"Self-calibration"): two-view constraints (the equal singular values of ``K^T F K``, or the
Sampson error of an essential matrix over candidate focal lengths) trade the focal length
against the rotation and came 5-10 % low on seq 07. Tracks over several frames fix each
point's depth across the window, and that pins the focal length:

1. :func:`chain_tracks`: the grid points of a window's first frame carried through the
   consecutive dense flows (forward-backward consistent at every step, inside the image,
   on texture), complete tracks only; a window ends early where most tracks leave the image
   (a narrow camera turning by its field of view). Each window is tracked twice
   (:func:`window_tracks`): forward from its first frame and back from its last through the
   backward flows, since the tracks come out biased on the side the camera turns toward and
   that side swaps when time runs back.
2. :func:`calibrate_window`: Levenberg-Marquardt over the focal length (log ``f``, square
   pixels), optionally the principal point, each frame's pose relative to the first
   (``T_k_0``; the second frame's translation has unit length: the gauge) and each track's
   inverse depth in the first frame; Huber-weighted reprojection errors; the inverse depths
   eliminated by their Schur complement (each touches one track). Initialised from the
   essential matrices at the prior focal length (it converges from 0.45 w to 1.0 w on
   KITTI). Its answer carries the Gauss-Newton standard deviation of log ``f``, the window's
   rotation and its reprojection RMS.
3. :func:`combine_windows`: windows whose rotation is below ``min_rotation_deg`` or whose
   standard deviation is above ``max_sd_log_f`` do not observe the focal length (a straight
   drive); the others are combined in log space (inverse-variance weights within a turn,
   each turn, a run of overlapping windows, counted once; windows beyond 3 robust deviations
   dropped), and the confidence is the *empirical* spread of the windows
   (on real video the formal deviation is several times too small: the flow's errors are
   correlated). Fewer than ``min_windows`` observing windows: the prior, with the reason.
4. The principal point (:func:`joint_principal_point`): one window hardly separates it from
   f, but turns in both directions pull f in opposite directions where it is wrong, so the
   observing windows are fitted together with (f, cx, cy) shared; off the centre by more than
   3 % of the width (a crop), the windows are fitted again with it. Nearer the centre (a
   camera's own offset) only its cx is taken, f staying that of the windows at the centre:
   the turns (yaw) pin cx, which sets each step's direction (on KITTI 07 the snippet ATE
   halves with it), while cy, which only pitching would pin, wanders by more than its offset;
   fitted again at the found cx the windows' f came further from the truth (−2.3 % against
   −1.6 %, docs/experiments/real_video.md, "Seventh session").
5. Lens distortion: one radial term of the division model ``p = c + (p_d - c) / (1 + k1 r^2)``
   (``r`` in half image widths) fitted jointly with f over the observing windows; detected
   above ``|k1| = 0.06`` (renders through a barrel lens: found with the right sign at 35-75 %
   of its size; undistorted renders and KITTI: up to 0.04). Detection, not correction: the
   answer's K stays a pinhole K (with the jointly fitted f where distortion is detected).

Pixels follow :mod:`savo.geometry` (centres at integers); the image centre is
``((w - 1) / 2, (h - 1) / 2)``. Nothing here returns NaN: every non-finite intermediate drops
the window.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from savo.geometry.two_view import essential_pose, rotation_angle_deg, rotation_or_essential, triangulate_depth

__all__ = [
    "PRIOR_FX_RATIO",
    "SelfCalibrationSettings",
    "WindowCalibration",
    "TrackWindow",
    "IntrinsicsEstimate",
    "prior_intrinsics",
    "chain_tracks",
    "calibrate_window",
    "joint_principal_point",
    "combine_windows",
    "window_tracks",
    "window_both_ways",
    "one_window_tracks",
    "may_observe_focal",
    "window_turn_deg",
    "estimate_intrinsics",
    "estimate_from_windows",
    "observing_windows",
    "focal_change",
]

log = logging.getLogger(__name__)

#: The focal length where the video does not show it, as a fraction of the image width:
#: 0.7 w is a 71 deg horizontal field of view, between a phone's main camera (0.75-0.85 w,
#: 60-67 deg in 16:9 video) and a KITTI-like car camera (0.58 w, 81 deg) or a dashcam
#: without fisheye (0.5-0.6 w): within about 20 % of all of them, and a focal length 20 %
#: off costs little on a straight road (where it stays unobserved).
PRIOR_FX_RATIO = 0.7


@dataclass(frozen=True)
class SelfCalibrationSettings:
    """Settings of the estimate (pixels at the resolution of the flows given).

    Attributes:
        window: frames a window spans (tracks over ``window - 1`` consecutive flows).
        stride: a window starts every ``stride`` frames.
        track_step: grid spacing of the tracks' first points.
        max_fb_error_px: forward-backward consistency bound of every step of a track.
        min_gradient: a track starts only where the first frame's gradient (Sobel, grey
            levels a pixel) is at least this (with gradients given).
        min_tracks: fewer complete tracks: the window is skipped.
        min_track_share: a window ends early at the last frame that this share of its
            tracks reaches (a narrow camera turning by its field of view loses them all).
        min_motion_px: median track displacement (first to last frame) below this: skipped
            (a standstill shows nothing).
        min_rotation_deg: a window that turns less (first to last frame) does not observe the
            focal length.
        huber_px: Huber threshold of the reprojection errors.
        iterations: Levenberg-Marquardt iterations per window at most.
        max_tracks: at most this many tracks of a window take part (evenly spread).
        max_sd_log_f: a window whose formal standard deviation of log f is larger does not
            observe it.
        max_rms_px: a window whose reprojection RMS (Huber-weighted) is larger is a failed fit.
        min_windows: fewer observing windows (a window and its reverse counting once): the prior.
        max_sd_estimate: the combined estimate's empirical standard deviation of log f above
            this: not observed (the prior).
        estimate_principal_point: after the focal length with the principal point at the
            centre, one bundle adjustment of all observing windows with (f, cx, cy) shared
            (:func:`joint_principal_point`); where its principal point lies more than
            ``pp_min_offset`` of the width from the centre (a cropped video: a camera's own
            offset is about 1 % of the width), the windows are fitted again with it; nearer,
            its cx alone replaces the centre's (``principal_point`` ``horizontal``).
        prior_fx_ratio: the prior focal length over the width.
        check_distortion: with the focal length observed, fit one radial term of the division
            model jointly with it over the observing windows (:attr:`IntrinsicsEstimate.distortion`).
        distortion_min_k1: ``|k1|`` above this (and above 3 standard deviations) is a
            detected distortion: 0.06 moves a point at the image's side edge by 6 % of its
            distance to the centre (undistorted renders and KITTI's rectified frames give
            up to 0.04: the flow's own errors).
    """

    window: int = 12
    stride: int = 4
    track_step: int = 8
    max_fb_error_px: float = 1.0
    min_gradient: float = 2.0
    min_tracks: int = 50
    min_track_share: float = 0.3
    min_motion_px: float = 1.0
    min_rotation_deg: float = 3.0
    huber_px: float = 1.0
    iterations: int = 30
    max_tracks: int = 300
    max_sd_log_f: float = 0.05
    max_rms_px: float = 1.0
    min_windows: int = 3
    max_sd_estimate: float = 0.03
    estimate_principal_point: bool = True
    pp_min_offset: float = 0.03
    prior_fx_ratio: float = PRIOR_FX_RATIO
    check_distortion: bool = True
    distortion_min_k1: float = 0.06

    def __post_init__(self):
        if self.window < 3:
            raise ValueError(f"a window needs at least 3 frames, got {self.window}")
        if self.stride < 1 or self.track_step < 1:
            raise ValueError(f"stride and track_step must be positive, got {self.stride}, {self.track_step}")
        if not 0.05 <= self.prior_fx_ratio <= 5.0:
            raise ValueError(f"prior_fx_ratio must be in [0.05, 5], got {self.prior_fx_ratio}")


@dataclass(frozen=True)
class WindowCalibration:
    """One window's bundle adjustment.

    Attributes:
        first_frame: index of the window's first frame in the flows given.
        fx: focal length (pixels; fy = fx).
        cx, cy: principal point (the image centre unless estimated).
        sd_log_f: Gauss-Newton standard deviation of log f (inf where not determined).
        rotation_deg: rotation between the first and the last frame.
        rms_px: RMS of the Huber-weighted reprojection errors.
        tracks: number of tracks.
        frames: frames the window spans.
        reverse: the window's tracks ran back in time (:class:`TrackWindow`).
    """

    first_frame: int
    fx: float
    cx: float
    cy: float
    sd_log_f: float
    rotation_deg: float
    rms_px: float
    tracks: int
    frames: int = 0
    reverse: bool = False


class TrackWindow(NamedTuple):
    """One window's tracks (:func:`window_tracks`).

    Attributes:
        first_frame: index of the first frame the tracks cover (in the flows given).
        tracks: (N, n, 2) pixel positions; in frame order, or with ``reverse`` from the last
            frame back to the first (the grid points of the window's last frame carried
            through the backward flows).
        reverse: the tracks run back in time.
    """

    first_frame: int
    tracks: np.ndarray
    reverse: bool = False


@dataclass(frozen=True)
class IntrinsicsEstimate:
    """The intrinsics of a video, estimated or the prior.

    Attributes:
        K: (3, 3) float64 intrinsics at the resolution of the flows given.
        source: ``estimated`` or ``prior``.
        observed: the focal length was observed (``source == "estimated"``).
        reason: why the prior was kept ('' where estimated).
        sd_log_f: empirical standard deviation of the estimate's log f (about its relative
            error); inf for the prior.
        windows: observing windows combined.
        windows_tried: windows fitted (observing or not).
        frames: frames the observing windows span (counted once).
        principal_point: ``estimated`` (both coordinates: a crop), ``horizontal`` (cx from
            the video, cy at the centre) or ``centre``.
        per_window: every fitted window (for diagnostics).
        distortion: ``detected`` (a radial term the pinhole model does not explain),
            ``none`` or ``not checked`` (the focal length was not observed).
        distortion_k1: the division-model term ``k1`` (radius in units of half the image
            width, see :func:`estimate_intrinsics`); 0 where not checked.
        distortion_sd: its Gauss-Newton standard deviation (inf where not checked).
    """

    K: np.ndarray
    source: str
    observed: bool
    reason: str
    sd_log_f: float
    windows: int
    windows_tried: int
    frames: int
    principal_point: str
    per_window: list[WindowCalibration] = field(default_factory=list, repr=False)
    distortion: str = "not checked"
    distortion_k1: float = 0.0
    distortion_sd: float = math.inf

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def confidence(self) -> float:
        """In [0, 1]: 1 - sd / max_sd of the combined estimate (0 for the prior)."""
        return 0.0 if not self.observed else float(np.clip(1.0 - self.sd_log_f / 0.03, 0.0, 1.0))


def _check_hw(image_hw) -> tuple[int, int]:
    h, w = (int(v) for v in image_hw)
    if h < 2 or w < 2:
        raise ValueError(f"image_hw must be (h, w) of at least 2 pixels, got {tuple(image_hw)}")
    return h, w


def prior_intrinsics(image_hw: tuple[int, int], fx_ratio: float = PRIOR_FX_RATIO) -> np.ndarray:
    """(3, 3) intrinsics of the prior: ``fx = fy = fx_ratio * w``, the principal point at the
    image centre.

    >>> prior_intrinsics((370, 1226))[0].round(1).tolist()
    [858.2, 0.0, 612.5]
    """
    h, w = _check_hw(image_hw)
    f = fx_ratio * w
    return np.array([[f, 0.0, (w - 1) / 2.0], [0.0, f, (h - 1) / 2.0], [0.0, 0.0, 1.0]])


def _sample(field2: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N, 2) bilinear samples of an (H, W, 2) field at points ``p`` (N, 2)."""
    import cv2

    x = np.ascontiguousarray(p[:, 0], dtype=np.float32)[:, None]
    y = np.ascontiguousarray(p[:, 1], dtype=np.float32)[:, None]
    return cv2.remap(np.ascontiguousarray(field2, dtype=np.float32), x, y, cv2.INTER_LINEAR)[:, 0].astype(np.float64)


def chain_tracks(
    flows_forward: list[np.ndarray],
    flows_backward: list[np.ndarray],
    gradient: np.ndarray | None = None,
    *,
    step: int = 8,
    max_fb_error: float = 1.0,
    min_gradient: float = 2.0,
    min_tracks: int = 0,
    min_share: float = 0.0,
) -> np.ndarray:
    """Tracks through consecutive flows: grid points of the first frame carried along.

    Args:
        flows_forward: n-1 (H, W, 2) flows ``F(k, k+1)`` in pixels.
        flows_backward: n-1 (H, W, 2) flows ``F(k+1, k)``.
        gradient: (H, W) gradient magnitude of the first frame (grey levels a pixel): tracks
            start only where it is at least ``min_gradient`` (None: everywhere).
        step: grid spacing (points at ``step // 2 + i * step``).
        max_fb_error: each step keeps a track where ``|F_fw(p) + F_bw(p + F_fw(p))|`` is below
            this and the new point lies inside the image.
    Returns:
        (N, n, 2) float64 pixel positions of the complete tracks in frames 0..n-1.
    """
    if len(flows_forward) == 0 or len(flows_forward) != len(flows_backward):
        raise ValueError(f"need as many backward as forward flows (at least one), got {len(flows_forward)} and {len(flows_backward)}")
    shape = np.shape(flows_forward[0])
    if len(shape) != 3 or shape[2] != 2 or any(np.shape(f) != shape for f in (*flows_forward, *flows_backward)):
        raise ValueError(f"flows must be (H, W, 2) arrays of one size, got {[np.shape(f) for f in flows_forward]}")
    h, w = shape[:2]
    ys, xs = np.mgrid[step // 2 : h : step, step // 2 : w : step]
    p = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64)
    if gradient is not None:
        if np.shape(gradient) != (h, w):
            raise ValueError(f"gradient must be ({h}, {w}), got {np.shape(gradient)}")
        p = p[np.asarray(gradient)[p[:, 1].astype(np.int64), p[:, 0].astype(np.int64)] >= min_gradient]
    if len(p) == 0:
        return np.zeros((0, len(flows_forward) + 1, 2))
    out = [p]
    alive = np.ones(len(p), dtype=bool)
    least = min_tracks
    for k, (fw, bw) in enumerate(zip(flows_forward, flows_backward)):
        q = out[-1]
        d = _sample(fw, q)
        q2 = q + d
        inside = (q2[:, 0] >= 0) & (q2[:, 0] <= w - 1) & (q2[:, 1] >= 0) & (q2[:, 1] <= h - 1)
        back = _sample(bw, np.clip(q2, 0, [w - 1, h - 1]))
        fb = np.hypot(d[:, 0] + back[:, 0], d[:, 1] + back[:, 1])
        still = alive & inside & (fb < max_fb_error) & np.all(np.isfinite(d), axis=1)
        if still.sum() < least:
            break
        if k == 0:  # the share of the first step's tracks (one step already loses the untrackable)
            least = max(min_tracks, min_share * still.sum())
        alive = still
        out.append(np.clip(q2, 0, [w - 1, h - 1]))
    return np.stack(out, axis=1)[alive]


def _skew(v: np.ndarray) -> np.ndarray:
    z = np.zeros(v.shape[:-1])
    return np.stack(
        [np.stack([z, -v[..., 2], v[..., 1]], -1), np.stack([v[..., 2], z, -v[..., 0]], -1), np.stack([-v[..., 1], v[..., 0], z], -1)],
        -2,
    )


def _exp_so3(w: np.ndarray) -> np.ndarray:
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    W = _skew(w)
    safe = np.maximum(th, 1e-12)
    a = np.where(th < 1e-8, 1.0, np.sin(th) / safe)
    b = np.where(th < 1e-8, 0.5, (1.0 - np.cos(th)) / safe**2)
    return np.eye(3) + a * W + b * (W @ W)


def _tangent(t: np.ndarray) -> np.ndarray:
    """(3, 2) orthonormal basis of the plane orthogonal to unit ``t``."""
    a = np.array([1.0, 0.0, 0.0]) if abs(t[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    b1 = np.cross(t, a)
    b1 /= np.linalg.norm(b1)
    return np.stack([b1, np.cross(t, b1)], axis=1)


class _Window:
    """State of one window's bundle adjustment (see :func:`calibrate_window`)."""

    def __init__(
        self, obs: np.ndarray, f: float, cx: float, cy: float, R: np.ndarray, t: np.ndarray, rho: np.ndarray, est_pp: bool,
        k1: float = 0.0, est_k1: bool = False,
    ):
        self.obs, self.f, self.cx, self.cy, self.R, self.t, self.rho, self.est_pp = obs, f, cx, cy, R, t, rho, est_pp
        self.k1, self.est_k1 = k1, est_k1
        self.g = (3 if est_pp else 1) + int(est_k1)  # global parameters: log f (, cx, cy) (, k1)
        self.nc = self.g + 5 + 6 * (obs.shape[1] - 2)
        self.radius_scale = None  # set by the distortion fit: the division model's unit radius (pixels)

    def state(self):
        return self.f, self.cx, self.cy, self.R, self.t, self.rho, self.k1

    def set_state(self, state) -> None:
        self.f, self.cx, self.cy, self.R, self.t, self.rho, self.k1 = state

    def undistorted(self, k1: float, cx: float, cy: float) -> np.ndarray:
        """The observations through the division model ``p = c + (p_d - c) / (1 + k1 r^2)``
        (r: distance to the principal point over :attr:`radius_scale`)."""
        if not k1:
            return self.obs
        d = self.obs - np.array([cx, cy])
        r2 = (d**2).sum(axis=-1, keepdims=True) / self.radius_scale**2
        return np.array([cx, cy]) + d / (1.0 + k1 * r2)

    def residual(self, f=None, cx=None, cy=None, R=None, t=None, rho=None, k1=None):
        f = self.f if f is None else f
        cx = self.cx if cx is None else cx
        cy = self.cy if cy is None else cy
        R = self.R if R is None else R
        t = self.t if t is None else t
        rho = self.rho if rho is None else rho
        k1 = self.k1 if k1 is None else k1
        o = self.undistorted(k1, cx, cy)
        m = np.stack([(o[:, 0, 0] - cx) / f, (o[:, 0, 1] - cy) / f, np.ones(len(o))], axis=1)
        Y = (m @ R.transpose(0, 2, 1)).transpose(1, 0, 2) + rho[:, None, None] * t[None]  # R_k m + rho t_k
        # a point behind a camera (a step too far) gets a large, finite error
        Y[..., 2] = np.maximum(Y[..., 2], 1e-6)
        z = Y[..., 2]
        p = np.stack([f * Y[..., 0] / z + cx, f * Y[..., 1] / z + cy], axis=-1)
        return p - o[:, 1:], m, Y

    def jacobians(self, m: np.ndarray, Y: np.ndarray):
        """(N, K, 2, g + 6) Jacobian of frame k's residuals in its own columns (the globals,
        then camera k's rotation and translation: :func:`_frame_columns`; the first camera's
        5 padded with a zero column), (N, K, 2) inverse-depth Jacobian, the tangent basis of
        the unit step. Frame k's residuals depend on no other camera: the dense
        (N, K, 2, nc) Jacobian would be zeros but for these columns."""
        n_pts, K = Y.shape[:2]
        f, R, t, rho, g = self.f, self.R, self.t, self.rho, self.g
        iz = 1.0 / Y[..., 2]
        xz, yz = Y[..., 0] * iz, Y[..., 1] * iz
        fiz = (f * iz)[..., None]
        # dp/dY = f/z [[1, 0, -x/z], [0, 1, -y/z]]; its rows times R_k: dp / d(ray of the first frame)
        PR0 = fiz * (R[None, :, 0, :] - xz[..., None] * R[None, :, 2, :])  # (N, K, 3)
        PR1 = fiz * (R[None, :, 1, :] - yz[..., None] * R[None, :, 2, :])
        J = np.zeros((n_pts, K, 2, g + 6))
        # log f: the projection's own f and the first frame's rays m(f) (dm/dlog f = -(mx, my, 0))
        mx, my = m[:, None, 0], m[:, None, 1]
        J[..., 0, 0] = f * xz - PR0[..., 0] * mx - PR0[..., 1] * my
        J[..., 1, 0] = f * yz - PR1[..., 0] * mx - PR1[..., 1] * my
        if self.est_pp:  # dm/dcx = (-1/f, 0, 0), dm/dcy = (0, -1/f, 0), and the direct shift
            J[..., 0, 1] = 1.0 - PR0[..., 0] / f
            J[..., 1, 1] = -PR1[..., 0] / f
            J[..., 0, 2] = -PR0[..., 1] / f
            J[..., 1, 2] = 1.0 - PR1[..., 1] / f
        # rotations: R_k exp(w) m ~ R_k m - R_k [m]x w, so a row a of dp/dw is -a^T [m]x = m x a
        mz = m[:, None, 2]
        for a, PRa in ((0, PR0), (1, PR1)):
            J[..., a, g] = my * PRa[..., 2] - mz * PRa[..., 1]
            J[..., a, g + 1] = mz * PRa[..., 0] - mx * PRa[..., 2]
            J[..., a, g + 2] = mx * PRa[..., 1] - my * PRa[..., 0]
        # translations: dp/dt_k = rho dp/dY (in the tangent plane of the unit step for the first)
        r_fiz = rho[:, None] * fiz[..., 0]  # (N, K)
        Pt = np.zeros((n_pts, K, 2, 3))
        Pt[..., 0, 0] = Pt[..., 1, 1] = r_fiz
        Pt[..., 0, 2] = -r_fiz * xz
        Pt[..., 1, 2] = -r_fiz * yz
        B = _tangent(t[0])
        J[:, 0, :, g + 3 : g + 5] = Pt[:, 0] @ B
        J[:, 1:, :, g + 3 : g + 6] = Pt[:, 1:]
        fz = f * iz
        Jr = np.stack([fz * (t[None, :, 0] - xz * t[None, :, 2]), fz * (t[None, :, 1] - yz * t[None, :, 2])], axis=-1)
        if self.est_k1:  # the observations move with k1: a numerical column
            eps = 1e-6
            J[..., g - 1] = (self.residual(k1=self.k1 + eps)[0] - self.residual()[0]) / eps
        return J, Jr, B

    def apply(self, dc: np.ndarray, dr: np.ndarray, B: np.ndarray):
        """The parameters after the step (dc: cameras and globals, dr: inverse depths)."""
        f = self.f * math.exp(float(np.clip(dc[0], -0.5, 0.5)))
        cx, cy = (self.cx + dc[1], self.cy + dc[2]) if self.est_pp else (self.cx, self.cy)
        g, K = self.g, len(self.R)
        # camera k's columns start at g + 5 + 6 (k - 1) (the first has 3 + 2)
        starts = g + np.concatenate([[0], 5 + 6 * np.arange(K - 1)]).astype(np.int64)
        R = self.R @ _exp_so3(dc[starts[:, None] + np.arange(3)])
        t = self.t.copy()
        t0 = t[0] + B @ dc[g + 3 : g + 5]
        t[0] = t0 / np.linalg.norm(t0)
        if K > 1:
            t[1:] = t[1:] + dc[starts[1:, None] + 3 + np.arange(3)]
        k1 = self.k1 + float(np.clip(dc[self.g - 1], -0.2, 0.2)) if self.est_k1 else self.k1
        return f, cx, cy, R, t, self.rho + dr, k1


@functools.lru_cache(maxsize=64)
def _frame_columns(K: int, g: int) -> tuple[np.ndarray, np.ndarray]:
    """The layout of a window's C = g + 5 + 6 (K - 1) parameters seen from its K frames (the
    ``g`` globals, log f first; the first camera's rotation and unit-step tangent, 5; then 6
    for each further camera): the (K, g + 6) place of each frame's own Jacobian columns among
    them (the first frame's padding column at C, a slot that is dropped), and the
    (K (g + 6), C + 1) 0/1 matrix that sums those columns into their places."""
    cols = np.full((K, g + 6), g + 5 + 6 * (K - 1), dtype=np.int64)
    cols[:, :g] = np.arange(g)
    cols[0, g : g + 5] = g + np.arange(5)
    for k in range(1, K):
        cols[k, g:] = g + 5 + 6 * (k - 1) + np.arange(6)
    place = np.zeros((cols.size, cols.max() + 1))
    place[np.arange(cols.size), cols.ravel()] = 1.0
    cols.setflags(write=False)
    place.setflags(write=False)
    return cols, place


def _normal_equations(J: np.ndarray, Jr: np.ndarray, r: np.ndarray, weight: np.ndarray, g: int):
    """Blocks of the weighted normal equations: (C, C) cameras, (N, C) cross terms, (N,)
    inverse depths, and both gradients. ``J``: (N, K, 2, g + 6) each frame's Jacobian in its
    own columns (:meth:`_Window.jacobians`; ``g`` global parameters); ``weight``: (N, K) per
    residual pair. Each frame's (g + 6)-square block is summed into its place (the same
    matrix as the dense ``J^T W J``, without its products of zeros)."""
    n_pts, K, _, q = J.shape
    cols, place = _frame_columns(K, g)
    C = place.shape[1] - 1
    WJ = J * weight[:, :, None, None]
    A = np.matmul(WJ.transpose(1, 3, 0, 2).reshape(K, q, 2 * n_pts), J.transpose(1, 0, 2, 3).reshape(K, 2 * n_pts, q))
    flat = (cols[:, :, None] * (C + 1) + cols[:, None, :]).ravel()
    Hcc = np.bincount(flat, weights=A.ravel(), minlength=(C + 1) ** 2).reshape(C + 1, C + 1)[:C, :C]
    h = WJ[:, :, 0] * Jr[:, :, 0, None] + WJ[:, :, 1] * Jr[:, :, 1, None]  # (N, K, q)
    Hcr = (h.reshape(n_pts, K * q) @ place)[:, :C]
    gk = (WJ[:, :, 0] * r[:, :, 0, None] + WJ[:, :, 1] * r[:, :, 1, None]).sum(axis=0)  # (K, q)
    gc = np.bincount(cols.ravel(), weights=gk.ravel(), minlength=C + 1)[:C]
    Wa = weight[..., None]
    Hrr = (Wa * Jr * Jr).sum(axis=(1, 2)) + 1e-9
    gr = (Wa * Jr * r).sum(axis=(1, 2))
    return Hcc, Hcr, Hrr, gc, gr


def _huber_cost(r: np.ndarray, huber: float) -> tuple[float, np.ndarray]:
    a = np.linalg.norm(r, axis=-1)
    cost = np.where(a < huber, a**2, 2.0 * huber * a - huber**2)
    weight = np.where(a < huber, 1.0, huber / np.maximum(a, 1e-12))
    return float(cost.sum()), weight


def _initial_window(tracks: np.ndarray, K0: np.ndarray):
    """(R (K, 3, 3), t (K, 3), rho (N,)) of T_k_0 from the essential matrices at ``K0``, scales
    from the triangulated depths' ratios, the second frame's step of unit length; None where an
    essential matrix is not found."""
    n = tracks.shape[1]
    first = tracks[:, 0]
    last = essential_pose(first, tracks[:, -1], K0)
    if last is None:
        return None
    depth_last = triangulate_depth(first, tracks[:, -1], K0, last.T_prev_new).depth_prev
    R, t = [], []
    for k in range(1, n):
        pose = last if k == n - 1 else essential_pose(first, tracks[:, k], K0)
        if pose is None:
            return None
        T = np.linalg.inv(pose.T_prev_new)  # T_k_0 (unit translation)
        depth_k = triangulate_depth(first, tracks[:, k], K0, pose.T_prev_new).depth_prev
        ratio = depth_last / depth_k  # |t_k| / |t_last|: one scene
        ratio = ratio[np.isfinite(ratio) & (ratio > 0)]
        scale = float(np.median(ratio)) if len(ratio) >= 10 else k / (n - 1)
        R.append(T[:3, :3])
        t.append(T[:3, 3] * scale)
    R, t = np.array(R), np.array(t)
    s1 = np.linalg.norm(t[0])
    if not (np.isfinite(s1) and s1 > 1e-9):
        return None
    t = t / s1
    d = depth_last / s1
    good = np.isfinite(d) & (d > 0)
    rho = np.where(good, 1.0 / np.where(good, d, 1.0), 1e-3)
    return R, t, rho


def calibrate_window(
    tracks: np.ndarray,
    image_hw: tuple[int, int],
    K0: np.ndarray | None = None,
    *,
    estimate_principal_point: bool = True,
    huber_px: float = 1.0,
    iterations: int = 30,
    max_tracks: int = 300,
    first_frame: int = 0,
) -> WindowCalibration | None:
    """Bundle adjustment of one window's tracks with the focal length free.

    Args:
        tracks: (N, n, 2) pixel positions of N tracks in n >= 3 frames (:func:`chain_tracks`).
        image_hw: (h, w) of the frames (the image centre is the principal point's start).
        K0: (3, 3) starting intrinsics (default :func:`prior_intrinsics`); its principal point
            is kept where ``estimate_principal_point`` is False.
        estimate_principal_point: (cx, cy) free too.
        huber_px: Huber threshold of the reprojection errors.
        iterations: Levenberg-Marquardt iterations at most.
        max_tracks: at most this many tracks take part (evenly spread over the list).
        first_frame: recorded in the answer.
    Returns:
        A :class:`WindowCalibration`, or None where the window could not be fitted (too few
        tracks, no essential matrix, a non-finite step).
    """
    tracks = np.asarray(tracks, dtype=np.float64)
    if tracks.ndim != 3 or tracks.shape[2] != 2 or tracks.shape[1] < 3:
        raise ValueError(f"tracks must be (N, n >= 3, 2) pixel positions, got shape {tracks.shape}")
    h, w = _check_hw(image_hw)
    K0 = prior_intrinsics((h, w)) if K0 is None else np.asarray(K0, dtype=np.float64)
    if K0.shape != (3, 3) or not np.all(np.isfinite(K0)) or K0[0, 0] <= 0:
        raise ValueError(f"K0 must be a finite 3x3 intrinsics matrix with fx > 0, got {np.asarray(K0).tolist()}")
    win = _prepare(tracks, K0, estimate_principal_point, max_tracks)
    if win is None or not _lm([win], huber_px, iterations, shared=False):
        return None
    return _summary(win, huber_px, first_frame)


def _prepare(tracks: np.ndarray, K0: np.ndarray, est_pp: bool, max_tracks: int) -> _Window | None:
    """A window's bundle adjustment initialised at ``K0``, or None (too few tracks, no
    essential matrix, non-finite residuals)."""
    if len(tracks) < 8 or not np.all(np.isfinite(tracks)):
        return None
    if len(tracks) > max_tracks:  # evenly over the list (the grid's order: spread over the image)
        tracks = tracks[np.linspace(0, len(tracks) - 1, max_tracks).astype(np.int64)]
    init = _initial_window(tracks, K0)
    if init is None:
        return None
    win = _Window(tracks, float(K0[0, 0]), float(K0[0, 2]), float(K0[1, 2]), *init, est_pp)
    r, _, _ = win.residual()
    return win if np.all(np.isfinite(r)) else None


def _linearise(win: _Window, huber: float):
    """The window's normal equations at its parameters: ``(Hcc, Hcr, Hrr, gc, gr, B)``."""
    r, m, Y = win.residual()
    _, weight = _huber_cost(r, huber)
    J, Jr, B = win.jacobians(m, Y)
    return (*_normal_equations(J, Jr, r, weight, win.g), B)


def _eliminate(lin, lam: float):
    """The damped camera-and-global system ``S dc = -b`` with the inverse depths eliminated,
    and their damped diagonal."""
    Hcc, Hcr, Hrr, gc, gr, _ = lin
    Hr = Hrr * (1.0 + lam)
    S = Hcc + lam * np.diag(np.diag(Hcc)) + 1e-12 * np.trace(Hcc) * np.eye(len(Hcc)) - (Hcr / Hr[:, None]).T @ Hcr
    return S, gc - Hcr.T @ (gr / Hr), Hr


def _window_cost(win: _Window, huber: float) -> float:
    return _huber_cost(win.residual()[0], huber)[0]


def _lm(wins: list[_Window], huber: float, iterations: int, *, shared: bool) -> bool:
    """Levenberg-Marquardt over windows; ``shared``: their global parameters (log f, cx, cy:
    the first ``g`` of each) are one set, eliminated last (every window's poses by their Schur
    complement); otherwise each window is its own problem (one window). False where no step
    could be taken from a non-finite start."""
    lam = 1e-3
    cost = sum(_window_cost(w, huber) for w in wins)
    if not np.isfinite(cost):
        return False
    g = wins[0].g
    for _ in range(iterations):
        lins = [_linearise(w, huber) for w in wins]
        accepted = done = False
        while lam < 1e8:
            steps = []
            systems = [_eliminate(lin, lam) for lin in lins]
            try:
                if shared:
                    A = np.zeros((g, g))
                    c = np.zeros(g)
                    parts = []
                    for S, b, _ in systems:
                        P = np.linalg.solve(S[g:, g:], np.concatenate([S[g:, :g], b[g:, None]], axis=1))
                        A += S[:g, :g] - S[:g, g:] @ P[:, :g]
                        c += b[:g] - S[:g, g:] @ P[:, g]
                        parts.append(P)
                    dg = -np.linalg.solve(A, c)
                    dcs = [np.concatenate([dg, -P[:, g] - P[:, :g] @ dg]) for P in parts]
                else:
                    dcs = [-np.linalg.solve(S, b) for S, b, _ in systems]
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            ok = True
            for w, dc, (_, _, Hr), (_, Hcr, _, _, gr, B) in zip(wins, dcs, systems, lins):
                dr = -(gr + Hcr @ dc) / Hr
                if not (np.all(np.isfinite(dc)) and np.all(np.isfinite(dr))):
                    ok = False
                    break
                steps.append(w.apply(dc, dr, B))
            if ok:
                trial = 0.0
                for w, state in zip(wins, steps):
                    r2 = w.residual(*state)[0]
                    if not np.all(np.isfinite(r2)):
                        trial = math.inf
                        break
                    trial += _huber_cost(r2, huber)[0]
                if trial < cost:
                    for w, state in zip(wins, steps):
                        w.set_state(state)
                    done = cost - trial < 1e-7 * cost
                    cost = trial
                    lam = max(lam / 3.0, 1e-7)
                    accepted = True
                    break
            lam *= 5.0
        if not accepted or done:
            break
    return True


def _summary(win: _Window, huber: float, first_frame: int, reverse: bool = False) -> WindowCalibration | None:
    """The window's answer with the Gauss-Newton standard deviation of log f (every other
    parameter eliminated)."""
    S = _eliminate(_linearise(win, huber), 0.0)[0]
    r = win.residual()[0]
    cost = _huber_cost(r, huber)[0]
    dof = max(1, r.size - win.nc - len(win.rho))
    unit = np.zeros(win.nc)
    unit[0] = 1.0
    try:
        var = float(np.linalg.solve(S, unit)[0]) * cost / dof
    except np.linalg.LinAlgError:
        var = math.inf
    sd = math.sqrt(var) if np.isfinite(var) and var > 0 else math.inf
    if not all(np.isfinite(v) for v in (win.f, win.cx, win.cy)) or win.f <= 0:
        return None
    return WindowCalibration(
        first_frame=int(first_frame),
        fx=float(win.f),
        cx=float(win.cx),
        cy=float(win.cy),
        sd_log_f=sd,
        rotation_deg=rotation_angle_deg(win.R[-1]),
        rms_px=math.sqrt(cost / max(1, r.shape[0] * r.shape[1])),
        tracks=len(win.obs),
        frames=win.obs.shape[1],
        reverse=reverse,
    )


def joint_principal_point(
    tracks: list[np.ndarray],
    image_hw: tuple[int, int],
    K0: np.ndarray,
    *,
    huber_px: float = 1.0,
    iterations: int = 30,
    max_tracks: int = 300,
) -> tuple[float, float, float] | None:
    """``(fx, cx, cy)`` shared by several windows, by one bundle adjustment over all of them.

    One window hardly separates the principal point from the focal length and its rotation,
    but turns in both directions move the focal length's estimate in opposite directions
    where the principal point is wrong: fitted together, they pin it.

    Args:
        tracks: the windows' (N_i, n_i, 2) tracks (:func:`chain_tracks`); windows that turn.
        image_hw: (h, w) of the frames.
        K0: (3, 3) starting intrinsics.
    Returns:
        The shared values, or None where fewer than two windows could be set up.
    """
    _check_hw(image_hw)
    K0 = np.asarray(K0, dtype=np.float64)
    wins = [_prepare(np.asarray(t, dtype=np.float64), K0, False, max_tracks) for t in tracks]
    wins = [w for w in wins if w is not None and _lm([w], huber_px, iterations, shared=False)]
    return _joint(wins, (float(np.median([w.f for w in wins])) if wins else 0.0), huber_px, iterations)


def _joint(wins: list[_Window], f0: float, huber: float, iterations: int) -> tuple[float, float, float] | None:
    """Windows fitted one by one (principal point fixed), refitted together with (f, cx, cy)
    shared, starting at ``f0`` and their principal point."""
    if len(wins) < 2:
        return None
    shared = [_Window(w.obs, f0, w.cx, w.cy, w.R.copy(), w.t.copy(), w.rho.copy(), True) for w in wins]
    if not _lm(shared, huber, iterations, shared=True):
        return None
    values = (shared[0].f, shared[0].cx, shared[0].cy)
    return values if all(np.isfinite(v) for v in values) and values[0] > 0 else None


def _distortion(wins: list[_Window], huber: float, iterations: int, radius_scale: float) -> tuple[float, float, float] | None:
    """``(k1, sd of k1, f)`` of one division-model term shared by the windows (principal
    point fixed at theirs), fitted jointly with the focal length; None where it fails."""
    if len(wins) < 2:
        return None
    shared = []
    for w in wins:
        d = _Window(w.obs, w.f, w.cx, w.cy, w.R.copy(), w.t.copy(), w.rho.copy(), False, 0.0, True)
        d.radius_scale = radius_scale
        shared.append(d)
    f0 = float(np.exp(np.median(np.log([w.f for w in wins]))))
    for d in shared:
        d.f = f0
    if not _lm(shared, huber, iterations, shared=True):
        return None
    g = shared[0].g
    A = np.zeros((g, g))
    cost, n_res, n_par = 0.0, 0, g
    for w in shared:
        S, _, _ = _eliminate(_linearise(w, huber), 0.0)
        A += S[:g, :g] - S[:g, g:] @ np.linalg.solve(S[g:, g:], S[g:, :g])
        r = w.residual()[0]
        cost += _huber_cost(r, huber)[0]
        n_res += r.size
        n_par += w.nc - g + len(w.rho)
    try:
        var = float(np.linalg.inv(A)[g - 1, g - 1]) * cost / max(1, n_res - n_par)
    except np.linalg.LinAlgError:
        return None
    k1, f = shared[0].k1, shared[0].f
    if not (np.isfinite(k1) and np.isfinite(var) and var > 0):
        return None
    return float(k1), math.sqrt(var), float(f)


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    o = np.argsort(x)
    c = np.cumsum(w[o])
    return float(x[o][np.searchsorted(c, 0.5 * c[-1])])


def _observing(windows: list[WindowCalibration], st: SelfCalibrationSettings) -> list[WindowCalibration]:
    return [
        c for c in windows
        if c.rotation_deg >= st.min_rotation_deg and c.sd_log_f <= st.max_sd_log_f and c.rms_px <= st.max_rms_px
    ]


def combine_windows(
    windows: list[WindowCalibration],
    image_hw: tuple[int, int],
    settings: SelfCalibrationSettings | None = None,
    *,
    windows_tried: int | None = None,
    principal_point: tuple[float, float] | None = None,
) -> IntrinsicsEstimate:
    """The video's focal length from its windows' fits, or the prior with the reason.

    Args:
        windows: fitted windows (:func:`calibrate_window`).
        image_hw: (h, w) of the frames.
        settings: the thresholds (:class:`SelfCalibrationSettings`).
        windows_tried: windows considered (default ``len(windows)``), for the reason.
        principal_point: (cx, cy) off the centre that the windows were fitted with (see
            :func:`pool_principal_point`); None: the image centre.
    """
    st = settings or SelfCalibrationSettings()
    h, w = _check_hw(image_hw)
    prior = prior_intrinsics((h, w), st.prior_fx_ratio)
    tried = len(windows) if windows_tried is None else int(windows_tried)
    good = _observing(windows, st)

    def keep_prior(reason: str) -> IntrinsicsEstimate:
        return IntrinsicsEstimate(prior, "prior", False, reason, math.inf, len(good), tried, 0, "centre", list(windows))

    if tried == 0:
        return keep_prior("no window with enough tracks and motion (a static, blank or too short video)")
    if _distinct_windows(good, st.window) < st.min_windows:
        turning = sum(c.rotation_deg >= st.min_rotation_deg for c in windows)
        return keep_prior(
            f"the motion does not show the focal length: {len(good)} of {tried} windows observe it "
            f"({turning} turn by {st.min_rotation_deg:g} deg or more), {st.min_windows} needed"
        )
    lf = np.log([c.fx for c in good])
    wt = 1.0 / np.maximum([c.sd_log_f for c in good], 1e-4) ** 2
    centre = _weighted_median(lf, wt)
    mad = 1.4826 * float(np.median(np.abs(lf - centre)))
    inlier = np.abs(lf - centre) <= 3.0 * max(mad, 0.01)
    lf, wt = lf[inlier], wt[inlier]
    used = [c for c, k in zip(good, inlier) if k]
    mean = _mean_over_turns(used, lf, wt, st.window)
    n_eff = float(wt.sum() ** 2 / (wt**2).sum())
    spread = math.sqrt(float((wt * (lf - mean) ** 2).sum() / wt.sum()) * len(lf) / max(1, len(lf) - 1))
    sd = max(spread / math.sqrt(n_eff), math.sqrt(1.0 / wt.sum()))
    frames = len({c.first_frame + k for c in used for k in range(c.frames or st.window)})
    if _distinct_windows(used, st.window) < st.min_windows or sd > st.max_sd_estimate:
        return keep_prior(
            f"the windows disagree: {len(used)} consistent windows, sd of log f {sd:.3f} "
            f"(at most {st.max_sd_estimate:g} accepted)"
        )
    f = math.exp(mean)
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    if principal_point is not None:
        cx, cy = (float(v) for v in principal_point)
    K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    pp = "centre" if principal_point is None else "estimated"
    return IntrinsicsEstimate(K, "estimated", True, "", sd, len(used), tried, frames, pp, list(windows))


def _distinct_windows(windows: list[WindowCalibration], window: int) -> int:
    """How many windows of frames these fits come from: a window tracked forward and its
    reverse (:func:`window_tracks`) share their frames and flows and count once (with each
    counted, a stream's estimate on 07 settled on two windows, and their distortion check
    found a false radial term that took f 28 % off)."""
    return len({c.first_frame + c.frames - window if c.reverse else c.first_frame for c in windows})


def _mean_over_turns(used: list[WindowCalibration], lf: np.ndarray, wt: np.ndarray, window: int) -> float:
    """The mean of the windows' log f: inverse-variance weighted within each run of windows
    whose frames overlap (one turn: they share frames, tracks and the flow's errors, so their
    formal deviations are not independent), and each run counted once. On 07's left-top crop
    one turn's windows came 6 % low and the other's 1 %, and the windows' own weights gave
    the first most of the say (docs/experiments/real_video.md, "Seventh session")."""
    order = np.argsort([c.first_frame for c in used], kind="stable")
    runs, end = [], -1
    for i in order:
        c = used[i]
        if not runs or c.first_frame > end:
            runs.append([])
        runs[-1].append(i)
        end = max(end, c.first_frame + (c.frames or window) - 1)
    return float(np.mean([(wt[r] * lf[r]).sum() / wt[r].sum() for r in map(np.asarray, runs)]))


def window_tracks(
    flows_forward: list[np.ndarray],
    flows_backward: list[np.ndarray],
    gradients: list[np.ndarray] | None = None,
    settings: SelfCalibrationSettings | None = None,
) -> list[TrackWindow]:
    """Every window with enough tracks and motion, both ways: windows of ``settings.window``
    frames every ``settings.stride`` frames, each tracked forward from its first frame and
    back from its last (:func:`one_window_tracks`; fewer frames, at least 3, where the
    tracks leave the image sooner).

    Why both ways: a window's tracks come out biased on the side of the image the camera
    turns toward, where the flow field is new (KITTI 07 and its crops: that half's tracks
    alone give f 5-15 % low, the other half's near the truth, in left and right turns alike);
    tracked back in time the camera turns the other way, and the two directions' biases
    largely cancel in the combined estimate (docs/experiments/real_video.md, "Which tracks
    come low").

    ``gradients``: None, or one per frame (``len(flows_forward) + 1``)."""
    st = settings or SelfCalibrationSettings()
    if len(flows_forward) != len(flows_backward):
        raise ValueError(f"need as many backward as forward flows, got {len(flows_forward)} and {len(flows_backward)}")
    if gradients is not None and len(gradients) < len(flows_forward) + 1:
        raise ValueError(f"need a gradient per frame ({len(flows_forward) + 1}), got {len(gradients)}")
    out = []
    span = st.window - 1
    for s in range(0, len(flows_forward) - span + 1, st.stride):
        out += window_both_ways(flows_forward[s : s + span], flows_backward[s : s + span], s,
                                None if gradients is None else gradients[s],
                                None if gradients is None else gradients[s + span], st)
    return out


def window_both_ways(
    flows_forward: list[np.ndarray],
    flows_backward: list[np.ndarray],
    first_frame: int,
    gradient_first: np.ndarray | None,
    gradient_last: np.ndarray | None,
    settings: SelfCalibrationSettings,
    *,
    reverse: bool = True,
) -> list[TrackWindow]:
    """The window of these consecutive flows (its first frame ``first_frame``): its forward
    tracks from the first frame and, with ``reverse``, its reverse tracks from the last
    (:func:`one_window_tracks`, each frame's gradient where given), those that hold. A
    reverse window that ends early names the earliest frame its tracks reach."""
    out = []
    tracks = one_window_tracks(flows_forward, flows_backward, gradient_first, settings)
    if tracks is not None:
        out.append(TrackWindow(first_frame, tracks))
    if reverse:
        tracks = one_window_tracks(flows_forward, flows_backward, gradient_last, settings, reverse=True)
        if tracks is not None:
            out.append(TrackWindow(first_frame + len(flows_forward) + 1 - tracks.shape[1], tracks, True))
    return out


def one_window_tracks(
    flows_forward: list[np.ndarray],
    flows_backward: list[np.ndarray],
    gradient: np.ndarray | None,
    settings: SelfCalibrationSettings,
    *,
    reverse: bool = False,
) -> np.ndarray | None:
    """One window's (N, n, 2) tracks (:func:`chain_tracks` with the settings' thresholds),
    None where it has fewer than 3 frames or ``min_tracks`` tracks, or moves less than
    ``min_motion_px`` (a standstill shows nothing). ``reverse``: from the window's last frame
    back (``gradient`` is then the last frame's), the tracks in that order."""
    st = settings
    if reverse:
        flows_forward, flows_backward = flows_backward[::-1], flows_forward[::-1]
    tracks = chain_tracks(flows_forward, flows_backward, gradient, step=st.track_step, max_fb_error=st.max_fb_error_px,
                          min_gradient=st.min_gradient, min_tracks=st.min_tracks, min_share=st.min_track_share)
    if tracks.shape[1] < 3 or len(tracks) < st.min_tracks:
        return None
    if np.median(np.linalg.norm(tracks[:, -1] - tracks[:, 0], axis=1)) < st.min_motion_px:
        return None
    return tracks


def window_turn_deg(tracks: np.ndarray, K: np.ndarray, rotation_only_px: float = 0.3) -> float:
    """How far a window's (N, n, 2) tracks turn from their first to their last frame under
    ``K`` (degrees): the best pure rotation of their rays where the flow it leaves has a median
    below ``rotation_only_px``, else the rotation of their essential matrix (a pure rotation
    fitted to a translating camera's flow takes part of the translation for a turn: seq 06's
    nearly straight windows read 2.3-3.5 deg so, 0.2-1.2 deg by their bundle adjustments);
    the ray rotation where no essential matrix is found."""
    motion = rotation_or_essential(tracks[:, 0], tracks[:, -1], K, rotation_only_px=rotation_only_px)
    return rotation_angle_deg(motion.rotation if motion.pure or motion.pose is None else motion.pose.T_prev_new)


def may_observe_focal(tracks: np.ndarray, K: np.ndarray, settings: SelfCalibrationSettings, share: float = 0.5) -> bool:
    """Whether a window's tracks turn enough (``share`` of ``min_rotation_deg``, by
    :func:`window_turn_deg` under ``K``) to be worth a fit: one that hardly turns does not
    observe f, and its fit would cost for nothing."""
    return window_turn_deg(tracks, K) >= share * settings.min_rotation_deg


def estimate_intrinsics(
    flows_forward: list[np.ndarray],
    flows_backward: list[np.ndarray],
    gradients: list[np.ndarray] | None = None,
    settings: SelfCalibrationSettings | None = None,
) -> IntrinsicsEstimate:
    """The intrinsics of a video from its consecutive dense flows.

    Every window (:func:`window_tracks`) that turns is fitted (:func:`calibrate_window`,
    the principal point at the image centre); with ``estimate_principal_point``, the
    observing windows are fitted together with (f, cx, cy) shared
    (:func:`joint_principal_point`), and where that principal point lies off the centre (a
    cropped video) the windows are fitted again with it fixed; the focal lengths are
    combined by :func:`combine_windows`.

    Args:
        flows_forward: T-1 (H, W, 2) flows ``F(t, t+1)`` of consecutive frames (pixels).
        flows_backward: T-1 (H, W, 2) flows ``F(t+1, t)``.
        gradients: None, or T (H, W) gradient magnitudes of the frames (tracks start on
            texture only).
        settings: :class:`SelfCalibrationSettings`.
    Returns:
        An :class:`IntrinsicsEstimate` at the flows' resolution (the prior, with the reason,
        where the video does not show the focal length).
    """
    st = settings or SelfCalibrationSettings()
    if len(flows_forward) == 0:
        raise ValueError("need at least one flow (two frames)")
    hw = np.shape(flows_forward[0])[:2]
    return estimate_from_windows(window_tracks(flows_forward, flows_backward, gradients, st), hw, st)


def estimate_from_windows(
    windows: list[TrackWindow], image_hw: tuple[int, int], settings: SelfCalibrationSettings | None = None,
    *, cache: dict | None = None,
) -> IntrinsicsEstimate:
    """:func:`estimate_intrinsics` from the windows' tracks (:class:`TrackWindow`,
    :func:`window_tracks`; a stream collects them as its frames come) of frames of
    ``image_hw`` (h, w).

    ``cache``: a dict kept by a caller that estimates again as windows come (one per stream,
    same settings and size): each window's turn test and its fit at a given K are kept there
    by the window's ``(first_frame, reverse)`` (the second item of each key), so an estimate
    fits only the windows it has not seen (the answer is the same: a window's fit depends on
    its tracks and K alone)."""
    st = settings or SelfCalibrationSettings()
    hw = _check_hw(image_hw)
    K0 = prior_intrinsics(hw, st.prior_fx_ratio)
    cache = {} if cache is None else cache

    def turns(window: TrackWindow) -> bool:
        key = ("turns", (window.first_frame, window.reverse))
        if key not in cache:
            cache[key] = may_observe_focal(window.tracks, K0, st)
        return cache[key]

    turning = [w for w in windows if turns(w)]

    def fit_one(window: TrackWindow, K: np.ndarray) -> tuple[WindowCalibration, _Window] | None:
        key = ("fit", (window.first_frame, window.reverse), K.tobytes())
        if key not in cache:
            win = _prepare(window.tracks, K, False, st.max_tracks)
            fit = None
            if win is not None and _lm([win], st.huber_px, st.iterations, shared=False):
                fit = _summary(win, st.huber_px, window.first_frame, window.reverse)
            cache[key] = None if fit is None else (fit, win)
        return cache[key]

    def fit_all(K: np.ndarray) -> tuple[list[WindowCalibration], list[_Window]]:
        fits, states = [], []
        for window in turning:
            done = fit_one(window, K)
            if done is not None:
                fits.append(done[0])
                states.append(done[1])
        return fits, states

    fits, states = fit_all(K0)
    pp = cx_only = None
    if st.estimate_principal_point:
        first = combine_windows(fits, hw, st, windows_tried=len(windows))
        observing = [w for c, w in zip(fits, states) if c in _observing(fits, st)]
        if len(observing) >= st.min_windows:
            f0 = first.fx if first.observed else float(np.median([w.f for w in observing]))
            joint = _joint(observing, f0, st.huber_px, st.iterations)
            h, w = hw
            if joint is not None and math.hypot(joint[1] - (w - 1) / 2.0, joint[2] - (h - 1) / 2.0) > st.pp_min_offset * w \
                    and 0 <= joint[1] <= w - 1 and 0 <= joint[2] <= h - 1:
                pp = (joint[1], joint[2])
                K1 = np.array([[joint[0], 0.0, pp[0]], [0.0, joint[0], pp[1]], [0.0, 0.0, 1.0]])
                fits, states = fit_all(K1)
            elif joint is not None and 0 <= joint[1] <= w - 1:
                cx_only = float(joint[1])
    est = combine_windows(fits, hw, st, windows_tried=len(windows), principal_point=pp)
    if cx_only is not None and est.observed:
        K = est.K.copy()
        K[0, 2] = cx_only
        est = dataclasses.replace(est, K=K, principal_point="horizontal")
    if st.check_distortion and est.observed:
        # The forward windows alone: the reverse ones' radial term on KITTI's rectified frames
        # at half size came out 0.062-0.077, above the detection's 0.06 (forward: 0.044).
        observing = [w for c, w in zip(fits, states) if c in _observing(fits, st) and not c.reverse]
        found = _distortion(observing, st.huber_px, st.iterations, hw[1] / 2.0)
        if found is not None:
            k1, sd, f_joint = found
            detected = abs(k1) > st.distortion_min_k1 and abs(k1) > 3.0 * sd
            est = dataclasses.replace(est, distortion="detected" if detected else "none", distortion_k1=k1, distortion_sd=sd)
            if detected:  # the focal length fitted with the radial term is the closer one (+8-9 % against +34-53 % on renders)
                K = est.K.copy()
                K[0, 0] = K[1, 1] = f_joint
                est = dataclasses.replace(est, K=K)
                log.warning(
                    "the video shows lens distortion (division-model k1 = %.3f +- %.3f, radius in half widths): "
                    "the pinhole intrinsics are approximate", k1, sd,
                )
    return est


def observing_windows(windows: list[WindowCalibration], settings: SelfCalibrationSettings | None = None) -> list[WindowCalibration]:
    """The windows that observe the focal length: they turn by ``min_rotation_deg`` or more,
    their formal deviation of log f is at most ``max_sd_log_f`` and their fit's RMS at most
    ``max_rms_px``."""
    return _observing(windows, settings or SelfCalibrationSettings())


def focal_change(
    windows: list[WindowCalibration],
    f_reference: float,
    *,
    last: int = 3,
    max_spread: float = 0.15,
    min_ratio: float = 1.10,
) -> float | None:
    """The focal length the last ``last`` observing windows (in order) agree on, where it
    differs from ``f_reference`` by more than the factor ``min_ratio``; None otherwise.

    "Agree": all of them lie on the same side of ``f_reference`` by more than half the margin
    and their largest and smallest log f within ``2 * max_spread`` of each other (one window,
    or windows that scatter about the reference, are not a change: on real video one
    window's focal length scatters by about 6 %; a narrow camera's windows after a zoom by
    up to 15 %); the change is their median.

    >>> w = [WindowCalibration(4 * i, f, 0.0, 0.0, 0.01, 5.0, 0.3, 200) for i, f in enumerate([300, 302, 298, 301])]
    >>> round(focal_change(w, 250.0), 1), focal_change(w, 290.0)
    (301.0, None)
    """
    if f_reference <= 0 or not math.isfinite(f_reference):
        raise ValueError(f"f_reference must be a positive focal length, got {f_reference}")
    if len(windows) < last:
        return None
    lf = np.log([c.fx for c in windows[-last:]])
    if lf.max() - lf.min() > 2.0 * max_spread:
        return None
    d = lf - math.log(f_reference)
    half = 0.5 * math.log(min_ratio)
    if not (np.all(d > half) or np.all(d < -half)):
        return None
    f = float(np.exp(np.median(lf)))
    ratio = f / f_reference
    return f if max(ratio, 1.0 / ratio) > min_ratio else None
