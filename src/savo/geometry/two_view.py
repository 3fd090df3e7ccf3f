"""Two-view geometry of a calibrated camera: correspondences from dense flow, the essential
matrix, triangulation.

Pure numpy / OpenCV functions on one image pair. Frames follow :mod:`savo.geometry`: pixels
``(u, v)`` with centres at integers, camera x right / y down / z forward, and the pose of the
pair is ``T_prev_new`` (maps points of the new camera into the previous one, the networks'
``T_{t-1}_t``), so a trajectory chains ``pose[t] = pose[t-1] @ T_prev_new``. OpenCV's
``recoverPose`` returns the inverse, ``x_new = R x_prev + t``; :func:`essential_pose`
converts.

The translation of a monocular pair has unit length: its scale comes from elsewhere (the
learned depth, :func:`triangulate_depth`).

A camera that moves 1 forward between the frames (``T_prev_new`` translates by +1 along z):
points 5 and 10 ahead of the new camera are 6 and 11 ahead of the previous one, and a road
1.65 below the camera is found 1.65 below it:

>>> import numpy as np
>>> K = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])
>>> T_prev_new = np.eye(4); T_prev_new[2, 3] = 1.0
>>> X_new = np.array([[1.0, 0.5, 5.0], [-2.0, -1.0, 10.0]]); X_prev = X_new + [0, 0, 1]
>>> pixels = lambda X: (X @ K.T)[:, :2] / X[:, 2:]
>>> tri = triangulate_depth(pixels(X_prev), pixels(X_new), K, T_prev_new)
>>> tri.depth_prev.round(6).tolist(), tri.depth_new.round(6).tolist()
([6.0, 11.0], [5.0, 10.0])
>>> x, z = np.meshgrid(np.linspace(-3, 3, 8), np.linspace(4, 20, 8))
>>> road = np.stack([x.ravel(), np.full(64, 1.65), z.ravel()], axis=1)
>>> plane = road_plane(road)
>>> round(plane.height, 6), plane.inlier_share, (plane.normal.round(6) + 0.0).tolist()
(1.65, 1.0, [0.0, 1.0, 0.0])
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = [
    "TwoViewPose",
    "flow_correspondences",
    "essential_pose",
    "Triangulation",
    "triangulate_depth",
    "derotated_parallax",
    "rotation_between_rays",
    "RayMotion",
    "rotation_or_essential",
    "rotation_angle_deg",
    "epipolar_distance",
    "backproject_points",
    "RoadPlane",
    "road_plane",
    "plane_homography",
]


def _check_points(name: str, p: np.ndarray, n: int | None = None) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or (n is not None and p.shape[0] != n):
        want = "(N, 2)" if n is None else f"({n}, 2)"
        raise ValueError(f"{name} must be {want} pixel coordinates, got shape {p.shape}")
    return p


def _check_K(K: np.ndarray) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"K must be a finite 3x3 intrinsics matrix with fx, fy > 0, got {K.tolist()}")
    return K


def flow_correspondences(
    flow_forward: np.ndarray, flow_backward: np.ndarray | None, *, step: int = 4, max_fb_error: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Grid points of the previous image and where the flow takes them, kept where the flow
    is forward-backward consistent.

    Args:
        flow_forward: (H, W, 2) float flow ``F(prev, new)`` in pixels (``(du, dv)``).
        flow_backward: (H, W, 2) float flow ``F(new, prev)``, same size; None: no consistency
            test (every grid point whose flow stays inside the image; test the points
            otherwise, e.g. with :func:`epipolar_distance`).
        step: grid spacing in pixels (points at ``step // 2 + k * step``).
        max_fb_error: a point is kept where ``|F_fw(p) + F_bw(p + F_fw(p))| < max_fb_error`` px
            and ``p + F_fw(p)`` lies inside the image.
    Returns:
        ``(p_prev, p_new)``: (N, 2) float64 pixel coordinates in the previous and the new image.
    """
    import cv2

    f = np.asarray(flow_forward)
    b = None if flow_backward is None else np.asarray(flow_backward)
    if f.ndim != 3 or f.shape[2] != 2 or (b is not None and b.shape != f.shape):
        raise ValueError(
            f"flows must be two (H, W, 2) arrays of one size (or one and None), got {f.shape} and "
            f"{None if b is None else b.shape}"
        )
    if step < 1:
        raise ValueError(f"step must be at least 1 pixel, got {step}")
    h, w = f.shape[:2]
    ys, xs = np.mgrid[step // 2 : h : step, step // 2 : w : step]
    d = f[ys, xs].astype(np.float32)
    x2, y2 = xs + d[..., 0], ys + d[..., 1]
    ok = (x2 >= 0) & (x2 <= w - 1) & (y2 >= 0) & (y2 <= h - 1)
    if b is not None:
        back = cv2.remap(b.astype(np.float32, copy=False), x2.astype(np.float32), y2.astype(np.float32), cv2.INTER_LINEAR)
        ok &= np.hypot(d[..., 0] + back[..., 0], d[..., 1] + back[..., 1]) < max_fb_error
    p_prev = np.stack([xs[ok], ys[ok]], axis=1).astype(np.float64)
    p_new = np.stack([x2[ok], y2[ok]], axis=1).astype(np.float64)
    return p_prev, p_new


@dataclass
class TwoViewPose:
    """The relative pose of an image pair from its essential matrix.

    Attributes:
        T_prev_new: (4, 4) float64, unit-length translation (points of the new camera -> previous).
        inliers: (N,) bool, the correspondences consistent with the essential matrix.
        n_inliers: ``inliers.sum()``.
    """

    T_prev_new: np.ndarray
    inliers: np.ndarray
    n_inliers: int


def essential_pose(
    p_prev: np.ndarray,
    p_new: np.ndarray,
    K: np.ndarray,
    *,
    threshold_px: float = 0.5,
    confidence: float = 0.999,
    max_cheirality_points: int = 500,
) -> TwoViewPose | None:
    """Robust essential matrix of the correspondences and the pose it implies.

    OpenCV's USAC estimator (``cv2.USAC_DEFAULT``: 5-point minimal solver, local
    optimisation on the inliers) with an epipolar threshold of ``threshold_px`` pixels; the
    cheirality test of ``cv2.recoverPose`` (which of the four decompositions puts the points in
    front of both cameras) runs on at most ``max_cheirality_points`` inliers spread evenly
    over the list (it triangulates every point it gets, and a few hundred decide it as well
    as thousands; points up to 10^4 step lengths away count, since a slow car's step is
    short against the scene).

    Args:
        p_prev, p_new: (N, 2) pixel coordinates of matching points, N >= 5.
        K: (3, 3) intrinsics of both images.
    Returns:
        A :class:`TwoViewPose`, or None where no essential matrix was found.
    """
    import cv2

    p_prev = _check_points("p_prev", p_prev)
    p_new = _check_points("p_new", p_new, len(p_prev))
    K = _check_K(K)
    if len(p_prev) < 5:
        return None
    E, mask = cv2.findEssentialMat(p_prev, p_new, K, cv2.USAC_DEFAULT, confidence, threshold_px)
    if E is None or E.shape[0] < 3 or mask is None:
        return None
    E = E[:3]
    inliers = mask.ravel().astype(bool)
    idx = np.flatnonzero(inliers)
    if len(idx) < 5:
        return None
    if len(idx) > max_cheirality_points:
        idx = idx[np.linspace(0, len(idx) - 1, max_cheirality_points).astype(np.int64)]
    # The overload with distanceThresh is chosen only when every argument is named.
    n_front, R, t, _, _ = cv2.recoverPose(
        E, np.ascontiguousarray(p_prev[idx]), np.ascontiguousarray(p_new[idx]), K,
        distanceThresh=1e4, R=None, t=None, mask=None, triangulatedPoints=None,
    )
    if n_front == 0 or not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        return None
    T_new_prev = np.eye(4)
    T_new_prev[:3, :3], T_new_prev[:3, 3] = R, t[:, 0] / max(np.linalg.norm(t), 1e-12)
    return TwoViewPose(np.linalg.inv(T_new_prev), inliers, int(inliers.sum()))


def _rays(p: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 3) unit viewing rays of pixels ``p`` (camera frame)."""
    ones = np.ones((len(p), 1))
    rays = np.concatenate([p, ones], axis=1) @ np.linalg.inv(K).T
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


class Triangulation(NamedTuple):
    """Depths of triangulated correspondences (NaN where the rays are parallel or the point
    lies behind either camera), in units of the pair's translation."""

    depth_prev: np.ndarray  # (N,) z in the previous camera
    depth_new: np.ndarray  # (N,) z in the new camera
    parallax_deg: np.ndarray  # (N,) angle between the two rays (small angles triangulate badly)


def triangulate_depth(p_prev: np.ndarray, p_new: np.ndarray, K: np.ndarray, T_prev_new: np.ndarray) -> Triangulation:
    """Depth of each correspondence in both cameras, in units of ``T_prev_new``'s translation.

    The closest points of the two viewing rays, by least squares on
    ``s r_new = u R r_prev + t`` (unit rays, distances ``s``, ``u``) with ``(R, t)`` of
    ``T_new_prev = inv(T_prev_new)``.
    """
    p_prev = _check_points("p_prev", p_prev)
    p_new = _check_points("p_new", p_new, len(p_prev))
    K = _check_K(K)
    T = np.linalg.inv(np.asarray(T_prev_new, dtype=np.float64))
    R, t = T[:3, :3], T[:3, 3]
    a = _rays(p_new, K)  # r_new
    b = _rays(p_prev, K) @ R.T  # R r_prev, in the new camera
    # Normal equations of [a, -b] [s, u]^T = t (s, u: distances along the unit rays).
    ab = np.einsum("ij,ij->i", a, b)
    at, bt = a @ t, b @ t
    det = 1.0 - ab**2
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (at - ab * bt) / det
        u = (ab * at - bt) / det
    parallax = np.degrees(np.arccos(np.clip(ab, -1.0, 1.0)))
    depth_new, depth_prev = s * a[:, 2], u * _rays(p_prev, K)[:, 2]
    bad = (det < 1e-12) | (s <= 0) | (u <= 0) | ~np.isfinite(depth_new) | ~np.isfinite(depth_prev)
    return Triangulation(np.where(bad, np.nan, depth_prev), np.where(bad, np.nan, depth_new), parallax)


def rotation_between_rays(p_prev: np.ndarray, p_new: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(4, 4) ``T_prev_new`` of the rotation that best maps the previous rays onto the new
    ones (orthogonal Procrustes on unit rays), with no translation: the pose of a pure
    rotation, where the essential matrix is degenerate."""
    p_prev = _check_points("p_prev", p_prev)
    p_new = _check_points("p_new", p_new, len(p_prev))
    K = _check_K(K)
    U, _, Vt = np.linalg.svd(_rays(p_new, K).T @ _rays(p_prev, K))
    R_new_prev = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    T = np.eye(4)
    T[:3, :3] = R_new_prev.T
    return T


def derotated_parallax(p_prev: np.ndarray, p_new: np.ndarray, K: np.ndarray, T_prev_new: np.ndarray) -> np.ndarray:
    """(N,) pixels between ``p_new`` and where the rotation alone would take ``p_prev``.

    What is left of the flow once the rotation is taken out comes from the translation: near
    zero everywhere, the pair is a pure rotation (or a standstill) and its translation
    direction is not observable.
    """
    p_prev = _check_points("p_prev", p_prev)
    p_new = _check_points("p_new", p_new, len(p_prev))
    K = _check_K(K)
    R_new_prev = np.asarray(T_prev_new, dtype=np.float64)[:3, :3].T
    H = K @ R_new_prev @ np.linalg.inv(K)  # the infinite homography prev -> new
    q = np.concatenate([p_prev, np.ones((len(p_prev), 1))], axis=1) @ H.T
    q = q[:, :2] / q[:, 2:3]
    return np.linalg.norm(q - p_new, axis=1)


class RayMotion(NamedTuple):
    """What :func:`rotation_or_essential` found between two views."""

    rotation: np.ndarray  # (4, 4) T_prev_new of the best pure rotation of the rays
    pure: bool  # its derotated parallax is below the threshold: a pure rotation (no translation seen)
    pose: TwoViewPose | None  # the essential matrix's pose where not pure (None there, or where none is found)


def rotation_or_essential(p_prev: np.ndarray, p_new: np.ndarray, K: np.ndarray, *, rotation_only_px: float = 0.3,
                          threshold_px: float = 0.5) -> RayMotion:
    """The motion between two views of the (N, 2) correspondences: the best pure rotation of
    their rays (:func:`rotation_between_rays`), which is the answer where the flow it leaves
    has a median (:func:`derotated_parallax`) below ``rotation_only_px`` (the essential matrix
    of a pure rotation is degenerate); else the essential matrix's pose
    (:func:`essential_pose` with ``threshold_px``)."""
    rotation = rotation_between_rays(p_prev, p_new, K)
    if np.median(derotated_parallax(p_prev, p_new, K, rotation)) < rotation_only_px:
        return RayMotion(rotation, True, None)
    return RayMotion(rotation, False, essential_pose(p_prev, p_new, K, threshold_px=threshold_px))


def rotation_angle_deg(R: np.ndarray) -> float:
    """The angle of a (3, 3) rotation matrix in degrees."""
    c = (np.trace(np.asarray(R, dtype=np.float64)[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def epipolar_distance(p_prev: np.ndarray, p_new: np.ndarray, K: np.ndarray, T_prev_new: np.ndarray) -> np.ndarray:
    """(N,) pixels from each ``p_prev`` to the epipolar line of its ``p_new`` in the previous
    image, ``|p_prev^T F p_new| / |(F p_new)_{1,2}|`` with ``F = K^-T [t]_x R K^-1`` of
    ``T_prev_new = [[R, t], [0, 1]]`` (any translation length; a zero one gives NaN: no
    epipolar geometry). A correspondence of a static scene point lies on its line whatever
    its depth: a flow vector off it is wrong or on a moving object.

    >>> K = np.array([[100.0, 0, 50], [0, 100.0, 20], [0, 0, 1]])
    >>> T = np.eye(4); T[0, 3] = 1.0  # a sideways step: epipolar lines are rows
    >>> epipolar_distance(np.array([[30.0, 10.0]]), np.array([[20.0, 11.0]]), K, T).round(4)
    array([1.])
    """
    p_prev = _check_points("p_prev", p_prev)
    p_new = _check_points("p_new", p_new, len(p_prev))
    K = _check_K(K)
    T = np.asarray(T_prev_new, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_prev_new must be (4, 4), got shape {T.shape}")
    t = T[:3, 3]
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    K_inv = np.linalg.inv(K)
    F = K_inv.T @ tx @ T[:3, :3] @ K_inv
    lines = np.concatenate([p_new, np.ones((len(p_new), 1))], axis=1) @ F.T  # F p_new, in the previous image
    algebraic = np.abs(np.einsum("ij,ij->i", p_prev, lines[:, :2]) + lines[:, 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        return algebraic / np.hypot(lines[:, 0], lines[:, 1])


def backproject_points(p: np.ndarray, depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 3) camera points of pixels ``p`` (N, 2) at z-depths ``depth`` (N,)."""
    p = _check_points("p", p)
    K = _check_K(K)
    rays = np.concatenate([p, np.ones((len(p), 1))], axis=1) @ np.linalg.inv(K).T
    return rays * (np.asarray(depth, dtype=np.float64) / rays[:, 2])[:, None]


class RoadPlane(NamedTuple):
    """A plane ``normal . X = height`` below a camera (:func:`road_plane`)."""

    normal: np.ndarray  # (3,) unit normal in the camera frame, pointing down (+y) to the road
    height: float  # the camera's distance to the plane, in the points' unit
    inlier_share: float  # the share of the points that lie on it


def road_plane(
    points: np.ndarray,
    *,
    iterations: int = 200,
    band: float = 0.02,
    max_tilt_deg: float = 20.0,
    min_points: int = 30,
    seed: int = 0,
) -> RoadPlane | None:
    """The dominant near-horizontal plane below the camera.

    RANSAC over 3-point planes whose normal lies within ``max_tilt_deg`` of the camera's
    y axis (down), an inlier within ``band`` times the plane's distance from the camera,
    then a least-squares refit on the inliers.

    Args:
        points: (N, 3) camera points (x right, y down, z forward), any unit.
    Returns:
        the plane (its normal, the camera's distance to it in the points' unit, the share
        of points on it), or None where no plane with ``min_points`` inliers was found.
    """
    X = np.asarray(points, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got shape {X.shape}")
    X = X[np.all(np.isfinite(X), axis=1)]
    if len(X) < max(3, min_points):
        return None
    rng = np.random.default_rng(seed)
    tri = rng.integers(0, len(X), size=(iterations, 3))
    a, b, c = X[tri[:, 0]], X[tri[:, 1]], X[tri[:, 2]]
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    valid = norm > 1e-12
    n[valid] /= norm[valid, None]
    n *= np.where(n[:, 1:2] < 0, -1.0, 1.0)  # normals point down (+y), towards the road
    d = np.einsum("ij,ij->i", n, a)
    valid &= (n[:, 1] >= np.cos(np.radians(max_tilt_deg))) & (d > 0)
    if not valid.any():
        return None
    n, d = n[valid], d[valid]
    counts = (np.abs(X @ n.T - d[None]) < band * d[None]).sum(axis=0)
    best = int(np.argmax(counts))
    inliers = np.abs(X @ n[best] - d[best]) < band * d[best]
    if inliers.sum() < min_points:
        return None
    P = X[inliers]
    centre = P.mean(axis=0)
    normal = np.linalg.svd(P - centre, full_matrices=False)[2][2]
    normal = normal if normal[1] > 0 else -normal
    height = float(normal @ centre)
    if not (np.isfinite(height) and height > 0):
        return None
    return RoadPlane(normal, height, float(inliers.mean()))


def plane_homography(K: np.ndarray, T_prev_new: np.ndarray, normal: np.ndarray, height: float) -> np.ndarray:
    """(3, 3) homography taking previous-image pixels of the plane ``normal . X = height``
    (previous camera's frame, ``T_prev_new``'s unit) to new-image pixels:
    ``K (R + t normal^T / height) K^-1`` with ``(R, t)`` of ``inv(T_prev_new)``."""
    K = _check_K(K)
    T = np.linalg.inv(np.asarray(T_prev_new, dtype=np.float64))
    n = np.asarray(normal, dtype=np.float64).reshape(3)
    if not (np.isfinite(height) and height > 0):
        raise ValueError(f"plane_homography: height must be positive, got {height}")
    return K @ (T[:3, :3] + np.outer(T[:3, 3], n) / float(height)) @ np.linalg.inv(K)
