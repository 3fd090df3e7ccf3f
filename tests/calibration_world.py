"""A ray-cast world with exact intrinsics for the self-calibration tests: a closed textured
hall (a road 1.5 m below the camera, a ceiling, walls 8 m either side and 80 m ahead and
behind) with four textured pillars, seen by a pinhole camera of any field of view and size
driving a straight or a turning path."""

from __future__ import annotations

import numpy as np

CAMERA_HEIGHT = 1.5
CEILING = -5.0  # y of the ceiling (y down)
HALF_WIDTH = 8.0
HALF_LENGTH = 80.0
PILLARS = ((-3.5, 14.0), (3.0, 22.0), (-4.5, 30.0), (4.0, 9.0))  # (x, z) of vertical cylinders
PILLAR_RADIUS = 0.6


def _texture(seed: int = 1, size: int = 1024) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    tex = rng.random((size, size)).astype(np.float32)
    tex = cv2.GaussianBlur(tex, (0, 0), 1.2)
    coarse = cv2.resize(rng.random((size // 16, size // 16)).astype(np.float32), (size, size), interpolation=cv2.INTER_CUBIC)
    tex = tex + 0.7 * coarse
    return cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX)


_TEX = _texture()


def intrinsics(hfov_deg: float, hw: tuple[int, int], principal_offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """(3, 3) K of a camera with a horizontal field of view ``hfov_deg`` over ``hw`` (h, w),
    the principal point ``principal_offset`` pixels off the image centre."""
    h, w = hw
    f = (w / 2.0) / np.tan(np.radians(hfov_deg) / 2.0)
    return np.array([[f, 0.0, (w - 1) / 2.0 + principal_offset[0]], [0.0, f, (h - 1) / 2.0 + principal_offset[1]], [0.0, 0.0, 1.0]])


def render(cam_to_world: np.ndarray, K: np.ndarray, hw: tuple[int, int], distortion_k1: float = 0.0,
           lens: np.ndarray | None = None) -> np.ndarray:
    """(h, w) uint8 grey image of the hall from a camera-to-world pose (x right, y down, z
    forward). ``distortion_k1``: a one-parameter division model (the ideal normalised point
    ``p`` appears at ``p_d`` with ``p = p_d / (1 + k1 |p_d|^2)``): k1 < 0 is a barrel lens.
    ``lens``: OpenCV distortion coefficients instead (each pixel's ray by OpenCV's own
    iterative undistortion of the pixel)."""
    import cv2

    h, w = hw
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    x = (u - K[0, 2]) / K[0, 0]
    y = (v - K[1, 2]) / K[1, 1]
    if distortion_k1:
        s = 1.0 + distortion_k1 * (x**2 + y**2)
        x, y = x / s, y / s
    if lens is not None:
        pixels = np.stack([u, v], -1).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
        ideal = cv2.undistortPoints(pixels, K, np.asarray(lens, dtype=np.float64), None, None, criteria=crit).reshape(h, w, 2)
        x, y = ideal[..., 0], ideal[..., 1]
    rays = np.stack([x, y, np.ones_like(x)], -1)
    d = rays @ cam_to_world[:3, :3].T
    o = cam_to_world[:3, 3]
    big = 1e9
    with np.errstate(divide="ignore", invalid="ignore"):
        hits = {
            "road": np.where(d[..., 1] > 1e-9, (CAMERA_HEIGHT - o[1]) / d[..., 1], big),
            "ceiling": np.where(d[..., 1] < -1e-9, (CEILING - o[1]) / d[..., 1], big),
            "right": np.where(d[..., 0] > 1e-9, (HALF_WIDTH - o[0]) / d[..., 0], big),
            "left": np.where(d[..., 0] < -1e-9, (-HALF_WIDTH - o[0]) / d[..., 0], big),
            "front": np.where(d[..., 2] > 1e-9, (HALF_LENGTH - o[2]) / d[..., 2], big),
            "back": np.where(d[..., 2] < -1e-9, (-HALF_LENGTH - o[2]) / d[..., 2], big),
        }
        # pillars: |(o + s d)_xz - c| = r, the nearer root
        a = d[..., 0] ** 2 + d[..., 2] ** 2
        for i, (px, pz) in enumerate(PILLARS):
            ox, oz = o[0] - px, o[2] - pz
            b = 2.0 * (ox * d[..., 0] + oz * d[..., 2])
            c = ox**2 + oz**2 - PILLAR_RADIUS**2
            disc = b**2 - 4.0 * a * c
            s = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
            hits[f"pillar{i}"] = np.where((disc > 0) & (s > 1e-6), s, big)
    names = list(hits)
    s_all = np.stack([np.where(np.isfinite(hits[n]) & (hits[n] > 0), hits[n], big) for n in names])
    which = np.argmin(s_all, axis=0)
    s = np.min(s_all, axis=0)
    X = o + s[..., None] * d
    tu = np.zeros((h, w))
    tv = np.zeros((h, w))
    for i, n in enumerate(names):
        m = which == i
        if n in ("road", "ceiling"):
            a1, a2 = X[..., 0], X[..., 2]
        elif n in ("left", "right"):
            a1, a2 = X[..., 2], X[..., 1]
        elif n in ("front", "back"):
            a1, a2 = X[..., 0], X[..., 1]
        else:
            px, pz = PILLARS[int(n[6:])]
            a1, a2 = np.arctan2(X[..., 0] - px, X[..., 2] - pz) * PILLAR_RADIUS, X[..., 1]
        tu[m] = a1[m] * 20.0 + 97.0 * i
        tv[m] = a2[m] * 20.0 + 211.0 * i
    grey = cv2.remap(_TEX, (tu % 1024).astype(np.float32), (tv % 1024).astype(np.float32), cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return np.clip(grey, 0, 255).astype(np.uint8)


def path(frames: int, *, yaw_deg_per_frame: float = 0.0, step_m: float = 0.4, turn_frames: tuple[int, int] | None = None) -> list[np.ndarray]:
    """Camera-to-world poses of a drive from z = -20 m: ``step_m`` a frame along the heading,
    the heading turning by ``yaw_deg_per_frame`` (within ``turn_frames`` (first, last) if given;
    positive: to the right); left then right turns alternate every 8 turning frames, so the
    hall's walls stay ahead."""
    poses, yaw, pos = [], 0.0, np.array([0.0, 0.0, -20.0])
    turning = 0
    for i in range(frames):
        T = np.eye(4)
        c, s = np.cos(yaw), np.sin(yaw)
        T[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
        T[:3, 3] = pos
        poses.append(T)
        on = turn_frames is None or turn_frames[0] <= i < turn_frames[1]
        if on and yaw_deg_per_frame:
            sign = 1.0 if (turning // 8) % 2 == 0 else -1.0
            yaw += sign * np.radians(yaw_deg_per_frame)
            turning += 1
        pos = pos + step_m * np.array([np.sin(yaw), 0.0, np.cos(yaw)])
    return poses


def flows(frames: list[np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """The self-calibration warm-up's flows of consecutive frames (OpenCV DIS ``medium``,
    forward and backward, from zero: :func:`~savo.infer.engine.geometric_pose.pair_flows`)
    and each frame's Sobel gradient (grey levels a pixel)."""
    import cv2

    from savo.infer.engine.geometric_pose import pair_flows

    fw, bw = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM), cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    pairs = [pair_flows(fw, bw, a, b) for a, b in zip(frames[:-1], frames[1:])]
    forward, backward = [f for f, _ in pairs], [b for _, b in pairs]
    grads = [cv2.magnitude(cv2.Sobel(f, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(f, cv2.CV_32F, 0, 1, ksize=3)) / 8.0 for f in frames]
    return forward, backward, grads
