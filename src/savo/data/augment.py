"""Training-time augmentation of a clip (Sec. 4.1: "random rotation, zoom, color jitter").

One set of parameters is drawn per clip and applied to every frame of it, so the frames
stay a consistent video of one (virtual) camera:

- **zoom + crop**: the native frame is resized to ``zoom`` times the output size
  (``zoom`` uniform in ``[1, zoom_max]``) and a random ``H x W`` window is cropped; K is
  resized (:func:`savo.geometry.resize_intrinsics`) and shifted
  (:func:`savo.geometry.crop_intrinsics`). Resizing and zoom are one resampling.
- **rotation**: an in-plane rotation by ``angle`` (uniform in ``+-rotation_deg``) about the
  principal point. Seen through K it is the image of the camera rotated about its own
  optical axis: pixel ``p`` moves to ``c + A (p - c)`` with ``A = K2 R2 K2^-1`` (``K2`` the
  upper-left 2x2 block of K, ``R2`` the 2-D rotation), which is exactly the homography
  ``K Rz K^-1``. So K stays valid unchanged, depth (the z coordinate) is unchanged, and
  camera-to-world poses become ``pose @ inv(Rz)`` (:func:`rotate_poses`). With square
  pixels ``A`` is a plain rotation; after an anisotropic resize it is the slightly skewed
  map above. Corners that come from outside the frame are filled by reflection
  (``BORDER_REFLECT_101``) rather than black, so no artificial black wedges appear;
  depth GT there is 0 (none).
- **colour jitter**: brightness, contrast, saturation (factors uniform in ``1 +- j``) and
  hue (a rotation of the YIQ chroma plane by up to ``+- j/2`` of a turn), composed into one
  affine colour map ``rgb -> M rgb + b`` that is the same for every pixel of every frame
  (contrast pivots on the clip's mean grey, not each frame's), so brightness constancy
  between frames - what the photometric loss relies on - is kept.

Depth GT follows the geometric part with nearest-neighbour sampling (0 = no depth).
Everything is a deterministic function of :class:`AugmentParams`, which
:func:`sample_augment_params` draws from a ``numpy.random.Generator``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from savo.geometry import crop_intrinsics, resize_intrinsics

__all__ = [
    "AugmentParams",
    "IDENTITY",
    "sample_augment_params",
    "GeometryPlan",
    "plan_geometry",
    "warp_image",
    "warp_depth",
    "colour_map",
    "apply_colour",
    "rotate_poses",
]


@dataclass(frozen=True)
class AugmentParams:
    """Parameters of one clip's augmentation; :data:`IDENTITY` is a plain resize."""

    zoom: float = 1.0  # >= 1: the frame is resized to zoom x (H, W) before cropping
    crop_x: int = 0  # top-left of the H x W crop in the zoomed frame
    crop_y: int = 0
    angle: float = 0.0  # radians; camera rotation about its optical axis
    brightness: float = 1.0
    contrast: float = 1.0
    saturation: float = 1.0
    hue: float = 0.0  # fraction of a full turn of the chroma plane


IDENTITY = AugmentParams()


def zoomed_size(out_hw: tuple[int, int], zoom: float) -> tuple[int, int]:
    """Size of the zoomed frame, never smaller than ``out_hw``."""
    h, w = out_hw
    return max(h, int(round(h * zoom))), max(w, int(round(w * zoom)))


def sample_augment_params(
    rng: np.random.Generator,
    out_hw: tuple[int, int],
    rotation_deg: float,
    zoom_max: float,
    color_jitter: float,
) -> AugmentParams:
    """Draw one clip's parameters.

    Always draws the same eight numbers in the same order, so changing one setting
    (say ``rotation_deg``) does not change the other draws for a given seed.
    """
    if zoom_max < 1.0:
        raise ValueError(f"zoom_max must be >= 1, got {zoom_max}")
    if rotation_deg < 0 or color_jitter < 0:
        raise ValueError(f"rotation_deg and color_jitter must be >= 0, got {rotation_deg}, {color_jitter}")
    u = rng.random(8)
    zoom = 1.0 + (zoom_max - 1.0) * u[0]
    zh, zw = zoomed_size(out_hw, zoom)
    crop_x = min(int(u[1] * (zw - out_hw[1] + 1)), zw - out_hw[1])
    crop_y = min(int(u[2] * (zh - out_hw[0] + 1)), zh - out_hw[0])
    angle = math.radians(rotation_deg) * (2.0 * u[3] - 1.0)
    j = color_jitter

    def factor(x: float) -> float:
        return max(0.0, 1.0 + j * (2.0 * x - 1.0))

    return AugmentParams(
        zoom=float(zoom),
        crop_x=crop_x,
        crop_y=crop_y,
        angle=float(angle),
        brightness=factor(u[4]),
        contrast=factor(u[5]),
        saturation=factor(u[6]),
        hue=float(0.5 * j * (2.0 * u[7] - 1.0)),
    )


@dataclass
class GeometryPlan:
    """How native frames map to the output frames of a clip.

    ``resized_hw`` is the zoomed size; ``warp`` is None for a pure crop, else the (2, 3)
    affine map from output pixels to pixels of the resized frame (crop and rotation);
    ``K`` is the output intrinsics; ``R_cam`` (3, 3) rotates points of the original camera
    frame into the rotated camera's frame (identity without rotation).
    """

    native_hw: tuple[int, int]
    out_hw: tuple[int, int]
    resized_hw: tuple[int, int]
    crop_xy: tuple[int, int]
    warp: np.ndarray | None
    K: np.ndarray
    R_cam: np.ndarray


def plan_geometry(
    K_native: np.ndarray, native_hw: tuple[int, int], out_hw: tuple[int, int], params: AugmentParams = IDENTITY
) -> GeometryPlan:
    """The geometric part of ``params`` for frames of size ``native_hw`` with intrinsics ``K_native``."""
    K_native = np.asarray(K_native, dtype=np.float64)
    if K_native.shape != (3, 3):
        raise ValueError(f"plan_geometry: K must be (3, 3), got {K_native.shape}")
    resized_hw = zoomed_size(out_hw, params.zoom)
    if not (0 <= params.crop_x <= resized_hw[1] - out_hw[1] and 0 <= params.crop_y <= resized_hw[0] - out_hw[0]):
        raise ValueError(
            f"plan_geometry: crop ({params.crop_x}, {params.crop_y}) outside the zoomed frame {resized_hw}"
        )
    K = crop_intrinsics(resize_intrinsics(K_native, tuple(native_hw), resized_hw), params.crop_x, params.crop_y)
    R_cam = np.eye(3)
    warp = None
    if params.angle != 0.0:
        ca, sa = math.cos(params.angle), math.sin(params.angle)
        R_cam = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])
        K2 = K[:2, :2]
        A = K2 @ R_cam[:2, :2] @ np.linalg.inv(K2)  # the homography K Rz K^-1 about c
        c = K[:2, 2]
        A_inv = np.linalg.inv(A)
        # output q = c + A (u - c) with u = p - crop, so p = crop + c + A^-1 (q - c).
        offset = np.array([params.crop_x, params.crop_y], dtype=np.float64) + c - A_inv @ c
        warp = np.concatenate([A_inv, offset[:, None]], axis=1)
    return GeometryPlan(
        native_hw=tuple(native_hw),
        out_hw=tuple(out_hw),
        resized_hw=resized_hw,
        crop_xy=(params.crop_x, params.crop_y),
        warp=warp,
        K=K,
        R_cam=R_cam,
    )


def _resize(img: np.ndarray, dst_hw: tuple[int, int], nearest: bool) -> np.ndarray:
    import cv2

    if img.shape[:2] == tuple(dst_hw):
        return img
    if nearest:
        # INTER_NEAREST_EXACT samples the source pixel whose centre is nearest under the
        # half-pixel convention of resize_intrinsics (plain INTER_NEAREST is off by a shift).
        flag = cv2.INTER_NEAREST_EXACT
    elif dst_hw[0] <= img.shape[0] and dst_hw[1] <= img.shape[1]:
        flag = cv2.INTER_AREA  # anti-aliased shrinking
    else:
        flag = cv2.INTER_LINEAR
    return cv2.resize(img, (dst_hw[1], dst_hw[0]), interpolation=flag)


def _apply(img: np.ndarray, plan: GeometryPlan, nearest: bool) -> np.ndarray:
    import cv2

    if img.shape[:2] != tuple(plan.native_hw):
        raise ValueError(f"frame of size {img.shape[:2]} does not match the plan's native size {plan.native_hw}")
    resized = _resize(img, plan.resized_hw, nearest)
    h, w = plan.out_hw
    if plan.warp is None:
        x0, y0 = plan.crop_xy
        return np.ascontiguousarray(resized[y0 : y0 + h, x0 : x0 + w])
    if nearest:
        return cv2.warpAffine(
            resized, plan.warp, (w, h), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT, borderValue=0,
        )
    return cv2.warpAffine(
        resized, plan.warp, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REFLECT_101
    )


def warp_image(img: np.ndarray, plan: GeometryPlan) -> np.ndarray:
    """(h0, w0, 3) uint8 native frame -> (H, W, 3) uint8 output frame (area / bilinear)."""
    return _apply(img, plan, nearest=False)


def warp_depth(depth: np.ndarray, plan: GeometryPlan) -> np.ndarray:
    """(h0, w0) float32 depth (0 = none) -> (H, W), nearest neighbour; outside the frame: 0."""
    return _apply(np.asarray(depth, dtype=np.float32), plan, nearest=True)


_GREY = np.array([0.299, 0.587, 0.114])
_RGB_TO_YIQ = np.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])


def colour_map(params: AugmentParams, mean_grey: float) -> np.ndarray | None:
    """(3, 4) affine map of uint8 RGB values ``[M | b]``, or None when it is the identity.

    Brightness ``x -> b x``; contrast ``x -> c (x - m) + m`` about the clip's mean grey m
    (after brightness); saturation ``x -> s x + (1 - s) grey(x)``; hue: rotation of the
    YIQ chroma plane. Grey values stay grey under saturation and hue, so the offset is
    ``(1 - c) b m`` on every channel.
    """
    if (params.brightness, params.contrast, params.saturation, params.hue) == (1.0, 1.0, 1.0, 0.0):
        return None
    b, c, s = params.brightness, params.contrast, params.saturation
    S = s * np.eye(3) + (1.0 - s) * np.outer(np.ones(3), _GREY)
    phi = 2.0 * math.pi * params.hue
    rot = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(phi), -math.sin(phi)], [0.0, math.sin(phi), math.cos(phi)]])
    H = np.linalg.inv(_RGB_TO_YIQ) @ rot @ _RGB_TO_YIQ
    M = H @ S * (c * b)
    offset = np.full(3, (1.0 - c) * b * mean_grey)
    return np.concatenate([M, offset[:, None]], axis=1)


def apply_colour(frames: list[np.ndarray], params: AugmentParams) -> list[np.ndarray]:
    """Apply the colour part of ``params`` identically to uint8 RGB ``frames`` (saturating)."""
    import cv2

    if (params.brightness, params.contrast, params.saturation, params.hue) == (1.0, 1.0, 1.0, 0.0):
        return frames
    mean_grey = float(np.mean([float(f.reshape(-1, 3).mean(0) @ _GREY) for f in frames]))
    m = colour_map(params, mean_grey)
    return [cv2.transform(f, m) for f in frames]


def rotate_poses(poses: np.ndarray, R_cam: np.ndarray) -> np.ndarray:
    """Camera-to-world poses (..., 4, 4) of the cameras rotated by ``R_cam`` (X_new = R_cam X).

    ``X_world = pose X = pose inv(T) X_new`` with ``T = [[R_cam, 0], [0, 1]]``.
    """
    T_inv = np.eye(4)
    T_inv[:3, :3] = np.asarray(R_cam, dtype=np.float64).T
    return np.asarray(poses, dtype=np.float64) @ T_inv

