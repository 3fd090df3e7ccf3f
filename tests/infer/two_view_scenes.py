"""A small ray-cast world for the geometric pose tests: a textured road 1.5 m below the
camera and a textured wall 40 m ahead, seen by a pinhole camera at KITTI-like 384x128."""

from __future__ import annotations

import numpy as np

HW = (128, 384)
K = np.array([[220.0, 0.0, 191.5], [0.0, 220.0, 50.0], [0.0, 0.0, 1.0]])
CAMERA_HEIGHT = 1.5
WALL_Z = 40.0


def _texture(seed: int = 0, size: int = 1024) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    tex = rng.random((size, size)).astype(np.float32)
    tex = cv2.GaussianBlur(tex, (0, 0), 1.5)
    return cv2.normalize(tex, None, 0, 255, cv2.NORM_MINMAX)


_TEX = _texture()


def _cast(cam_to_world: np.ndarray):
    """Per pixel: its camera ray (z = 1), the world ray's distance to the hit, whether it hit the road, the hit point."""
    h, w = HW
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T
    d = rays @ cam_to_world[:3, :3].T
    o = cam_to_world[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        s_road = np.where(d[..., 1] > 1e-9, (CAMERA_HEIGHT - o[1]) / d[..., 1], np.inf)
        s_wall = np.where(d[..., 2] > 1e-9, (WALL_Z - o[2]) / d[..., 2], np.inf)
    road = s_road < s_wall
    s = np.where(road, s_road, s_wall)
    return rays, s, road, o + s[..., None] * d


def render(cam_to_world: np.ndarray) -> np.ndarray:
    """(128, 384, 3) uint8 image of the world from a camera-to-world pose (x right, y down, z forward)."""
    import cv2

    _, _, road, X = _cast(cam_to_world)
    # texture coordinates: 24 px a metre on the road (x, z), 12 on the wall (x, y)
    tu = np.where(road, X[..., 0] * 24.0, X[..., 0] * 12.0) % 1024
    tv = np.where(road, X[..., 2] * 24.0, X[..., 1] * 12.0 + 500.0) % 1024
    grey = cv2.remap(_TEX, tu.astype(np.float32), tv.astype(np.float32), cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return np.repeat(np.clip(grey, 0, 255).astype(np.uint8)[..., None], 3, axis=2)


def pose(yaw_deg: float = 0.0, z: float = 0.0, x: float = 0.0) -> np.ndarray:
    a = np.radians(yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    T[:3, 3] = [x, 0.0, z]
    return T


def depth_of(cam_to_world: np.ndarray) -> np.ndarray:
    """(128, 384) float32 true z-depth of the render (what a perfect depth network returns)."""
    rays, s, _, _ = _cast(cam_to_world)
    return (s * rays[..., 2]).astype(np.float32)  # the hit is s * ray in the camera frame
