"""Lens distortion: OpenCV's pinhole distortion model, and the undistortion of whole frames.

The model (OpenCV's ``k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tx ty]]]]``, 4 to 14 numbers
as :data:`savo.io.camera_file.DISTORTION_COUNTS`) maps the ideal normalised image point
``x = (u - cx) / fx``, ``y = (v - cy) / fy`` of a pinhole camera to where the lens shows it;
a frame undistorted with :func:`undistortion_maps` is the pinhole camera's image with the
same K (pixels at the same scale, the principal point where it was): every consumer
downstream (the geometric pose, the depth, the written ``calib.txt``) sees a pinhole camera.
With the same K, a barrel lens (k1 < 0) loses a margin of its field of view at the edges;
a pincushion lens leaves a black margin.
"""

from __future__ import annotations

import numpy as np

from savo.geometry.arrays import check_array, check_pinhole_K

__all__ = ["distort_normalised", "undistortion_maps", "undistort_image", "edge_displacement_px", "check_distortion"]


def _coefficients(distortion) -> np.ndarray:
    d = np.zeros(14, dtype=np.float64)
    v = np.asarray(distortion, dtype=np.float64).reshape(-1)
    d[: v.size] = v
    return d


def distort_normalised(xy: np.ndarray, distortion) -> np.ndarray:
    """(N, 2) ideal normalised points -> (N, 2) distorted normalised points (OpenCV's model;
    the thin-prism and tilt terms beyond 12 coefficients are not modelled here: 14 refused).

    >>> distort_normalised(np.array([[0.5, 0.0]]), [-0.2, 0.0, 0.0, 0.0]).round(4).tolist()
    [[0.475, 0.0]]
    """
    check_array("xy", np.asarray(xy), ("N", 2), "distort_normalised")
    d = _coefficients(distortion)
    if np.asarray(distortion).size > 12:
        raise ValueError("the tilted-sensor model (14 coefficients) is not supported")
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = d[:12]
    x, y = xy[:, 0].astype(np.float64), xy[:, 1].astype(np.float64)
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r2 * r2
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r2 * r2
    return np.stack([xd, yd], axis=1)


def _corners_normalised(K: np.ndarray, hw: tuple[int, int], n: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """(normalised, pixel) points along the rays from the principal point to the corners and
    the edges' middles of an (h, w) image, ``n`` a ray."""
    h, w = hw
    t = np.linspace(0.0, 1.0, n)
    cx, cy = K[0, 2], K[1, 2]
    ends = [(0.0, 0.0), (w - 1.0, 0.0), (0.0, h - 1.0), (w - 1.0, h - 1.0), (0.0, cy), (w - 1.0, cy), (cx, 0.0), (cx, h - 1.0)]
    pts = np.concatenate([np.stack([cx + t * (u - cx), cy + t * (v - cy)], 1) for u, v in ends])
    return np.stack([(pts[:, 0] - cx) / K[0, 0], (pts[:, 1] - cy) / K[1, 1]], 1), pts


def check_distortion(K: np.ndarray, distortion, hw: tuple[int, int]) -> None:
    """ValueError where the model folds over inside the image (a point further out lands
    nearer the centre: coefficients of another camera, or fitted beyond their range), so that
    no undistortion exists.
    """
    K = check_pinhole_K(K, "check_distortion")
    d = np.asarray(distortion, dtype=np.float64).reshape(-1)
    if not np.isfinite(d).all():
        raise ValueError("the distortion coefficients contain NaN or infinite values")
    xy, _ = _corners_normalised(K, hw)
    xy = xy.reshape(8, -1, 2)
    dist = distort_normalised(xy.reshape(-1, 2), d).reshape(xy.shape)
    # Along each ray from the principal point the distorted point must move outwards.
    radius = np.linalg.norm(dist, axis=2)
    if (np.diff(radius, axis=1) <= 0).any():
        raise ValueError("the distortion coefficients fold the image over inside the frame (a point further out "
                         "lands nearer the centre): not this camera's coefficients?")


def edge_displacement_px(K: np.ndarray, distortion, hw: tuple[int, int]) -> float:
    """How far (pixels) the lens moves the farthest of the image's edge and corner points
    from where a pinhole camera would show them: a size of the distortion a user can read."""
    K = check_pinhole_K(K, "edge_displacement_px")
    xy, _ = _corners_normalised(K, hw, n=2)
    dist = distort_normalised(xy, distortion)
    du = (dist - xy) * np.array([K[0, 0], K[1, 1]])
    return float(np.max(np.linalg.norm(du, axis=1)))


def undistortion_maps(K: np.ndarray, distortion, hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """cv2.remap maps that turn (h, w) frames of the distorted camera into the pinhole
    camera's with the same K (fixed-point maps: the fast remap)."""
    import cv2

    K = check_pinhole_K(K, "undistortion_maps")
    h, w = int(hw[0]), int(hw[1])
    d = np.asarray(distortion, dtype=np.float64).reshape(-1)
    return cv2.initUndistortRectifyMap(K, d, None, K, (w, h), cv2.CV_16SC2)


def undistort_image(image: np.ndarray, maps: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(h, w[, c]) frame -> the same frame undistorted by :func:`undistortion_maps`' maps
    (bilinear; black where the distorted frame shows nothing)."""
    import cv2

    return cv2.remap(image, maps[0], maps[1], interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
