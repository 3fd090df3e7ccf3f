"""KITTI velodyne scans: reading them and projecting them into sparse ground-truth depth maps.

The depth benchmark of Table 1 compares predictions with sparse depth maps obtained by
projecting each velodyne scan of KITTI raw into the rectified colour camera. The rules
below are the community's (SfMLearner / Monodepth / Monodepth2 ``gt_depths.npz``) and are
kept exactly so that numbers compare with published ones:

- velodyne points are ``float32 (N, 4)`` rows ``x y z reflectance``; the reflectance is
  replaced by 1 to serve as the homogeneous coordinate;
- points behind the sensor (velodyne ``x < 0``) are dropped, and so are points whose
  projected camera depth is not positive;
- the projection is ``P_rect_0{cam} @ R_rect_00 (4x4) @ [R|T]_velo_to_cam``; a point lands on
  pixel ``u = round(u_proj) - 1``, ``v = round(v_proj) - 1`` (``np.round``, half to even),
  kept when ``0 <= u < W`` and ``0 <= v < H``. The ``- 1`` is the community's convention
  (it shifts the map by one pixel relative to this project's pixel-centre convention), and
  is reproduced on purpose: every published Eigen-split number was computed with it;
- where several points land on one pixel the nearest (smallest depth value) is kept;
- the depth value is the camera depth ``z`` of the projected point (``vel_depth=False``,
  the default and the published protocol) or the velodyne forward distance ``x``
  (``vel_depth=True``).

The image size comes from ``S_rect_02`` of ``calib_cam_to_cam.txt`` (width, height).
The KITTI object benchmark stores the same calibration as ``P2``, ``R0_rect`` and
``Tr_velo_to_cam`` in one file: :func:`generate_depth_map_object` applies the same rules.

The Eigen test list and the ``gt_depths.npz`` files built from these maps are in
:mod:`savo.eval.velodyne`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from savo.errors import DataError
from savo.io.kitti import read_calib_file

__all__ = [
    "load_velodyne_points",
    "project_velodyne_to_depth",
    "generate_depth_map",
    "generate_depth_map_object",
]


def _calib_entry(calib: dict[str, np.ndarray], key: str, size: int, path: Path) -> np.ndarray:
    if key not in calib:
        raise DataError(path, f"calibration entry {key!r} is missing")
    value = np.asarray(calib[key], dtype=np.float64).reshape(-1)
    if value.size != size:
        raise DataError(path, f"calibration entry {key!r} has {value.size} numbers, expected {size}")
    return value


def load_velodyne_points(velo_file: str | Path) -> np.ndarray:
    """Read a KITTI velodyne scan: ``(N, 4) float32`` rows ``x y z 1``.

    The file holds float32 ``x y z reflectance`` records; the reflectance column is set to 1
    so that each row is the homogeneous coordinate of the point (velodyne frame, metres).
    """
    path = Path(velo_file)
    if not path.is_file():
        raise DataError(path, "velodyne scan not found")
    raw = np.fromfile(path, dtype=np.float32)
    if raw.size == 0 or raw.size % 4:
        raise DataError(path, f"not a velodyne scan: {raw.size * 4} bytes is not a whole number of 16-byte points")
    points = raw.reshape(-1, 4)
    if not np.all(np.isfinite(points[:, :3])):
        raise DataError(path, "velodyne scan contains NaN or infinite coordinates")
    points[:, 3] = 1.0
    return points


def project_velodyne_to_depth(
    points: np.ndarray, P_velo_to_image: np.ndarray, image_shape: tuple[int, int], vel_depth: bool = False
) -> np.ndarray:
    """Rasterise velodyne points into a sparse depth map with the community's rules.

    Args:
        points: (N, 4) homogeneous velodyne points ``x y z 1``.
        P_velo_to_image: (3, 4) projection from velodyne coordinates to image pixels.
        image_shape: ``(H, W)``.
        vel_depth: store the velodyne ``x`` instead of the camera depth ``z``.
    Returns:
        (H, W) float32 depth in metres, 0 where no point landed.
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 4:
        raise ValueError(f"points must be (N, 4), got {points.shape}")
    P = np.asarray(P_velo_to_image, dtype=np.float64)
    if P.shape != (3, 4):
        raise ValueError(f"P_velo_to_image must be (3, 4), got {P.shape}")
    H, W = int(image_shape[0]), int(image_shape[1])
    pts = points.astype(np.float64)
    pts = pts[pts[:, 0] >= 0]  # behind the sensor
    proj = pts @ P.T  # (N, 3): (u z, v z, z)
    z = proj[:, 2]
    front = z > 0
    pts, proj, z = pts[front], proj[front], z[front]
    u = np.round(proj[:, 0] / z) - 1  # community convention, see the module docstring
    v = np.round(proj[:, 1] / z) - 1
    depth_value = pts[:, 0] if vel_depth else z
    inside = (u >= 0) & (v >= 0) & (u < W) & (v < H)
    u, v, depth_value = u[inside].astype(np.int64), v[inside].astype(np.int64), depth_value[inside]
    flat = v * W + u
    # Nearest point per pixel: sort by (pixel, depth) and keep the first of each pixel.
    order = np.lexsort((depth_value, flat))
    flat, depth_value = flat[order], depth_value[order]
    first = np.ones(len(flat), dtype=bool)
    first[1:] = flat[1:] != flat[:-1]
    depth = np.zeros(H * W, dtype=np.float64)
    depth[flat[first]] = depth_value[first]
    return depth.reshape(H, W).astype(np.float32)


def generate_depth_map(
    calib_dir: str | Path, velo_file: str | Path, cam: int = 2, vel_depth: bool = False
) -> np.ndarray:
    """Ground-truth depth of camera ``cam`` from one KITTI raw velodyne scan.

    Args:
        calib_dir: the date folder of KITTI raw holding ``calib_cam_to_cam.txt`` and
            ``calib_velo_to_cam.txt`` (e.g. ``raw/2011_09_26``).
        velo_file: ``.../velodyne_points/data/0000000069.bin``.
        cam: rectified camera index (2 = left colour, 3 = right colour).
        vel_depth: ``False`` (default, the published protocol): each pixel holds the
            camera depth ``z`` of its point; ``True``: the velodyne forward distance ``x``.
    Returns:
        (H, W) float32 depth in metres, 0 where there is no point; (H, W) from ``S_rect_02``.
    """
    calib_dir = Path(calib_dir)
    cam2cam_path = calib_dir / "calib_cam_to_cam.txt"
    velo2cam_path = calib_dir / "calib_velo_to_cam.txt"
    for p in (cam2cam_path, velo2cam_path):
        if not p.is_file():
            raise DataError(p, "KITTI raw calibration file not found")
    if cam not in (0, 1, 2, 3):
        raise ValueError(f"cam must be 0, 1, 2 or 3, got {cam}")
    cam2cam = read_calib_file(cam2cam_path)
    velo2cam = read_calib_file(velo2cam_path)

    velo_to_cam = np.eye(4)
    velo_to_cam[:3, :3] = _calib_entry(velo2cam, "R", 9, velo2cam_path).reshape(3, 3)
    velo_to_cam[:3, 3] = _calib_entry(velo2cam, "T", 3, velo2cam_path)
    width, height = _calib_entry(cam2cam, "S_rect_02", 2, cam2cam_path)
    R_rect = np.eye(4)
    R_rect[:3, :3] = _calib_entry(cam2cam, "R_rect_00", 9, cam2cam_path).reshape(3, 3)
    P_rect = _calib_entry(cam2cam, f"P_rect_0{cam}", 12, cam2cam_path).reshape(3, 4)
    P_velo_to_image = P_rect @ R_rect @ velo_to_cam
    points = load_velodyne_points(velo_file)
    return project_velodyne_to_depth(points, P_velo_to_image, (int(height), int(width)), vel_depth)


def generate_depth_map_object(
    calib_file: str | Path, velo_file: str | Path, image_shape: tuple[int, int], vel_depth: bool = False
) -> np.ndarray:
    """Depth of camera 2 from a KITTI object-benchmark scan (calib with ``P2``, ``R0_rect``,
    ``Tr_velo_to_cam``), with the same rules as :func:`generate_depth_map`.

    ``image_shape`` is ``(H, W)`` of ``image_2`` (the object calib does not store it).
    Returns (H, W) float32 metres, 0 where there is no point.
    """
    calib_file = Path(calib_file)
    if not calib_file.is_file():
        raise DataError(calib_file, "KITTI object calibration file not found")
    calib = read_calib_file(calib_file)
    P2 = _calib_entry(calib, "P2", 12, calib_file).reshape(3, 4)
    R0 = np.eye(4)
    R0[:3, :3] = _calib_entry(calib, "R0_rect", 9, calib_file).reshape(3, 3)
    Tr = np.eye(4)
    Tr[:3, :] = _calib_entry(calib, "Tr_velo_to_cam", 12, calib_file).reshape(3, 4)
    points = load_velodyne_points(velo_file)
    return project_velodyne_to_depth(points, P2 @ R0 @ Tr, image_shape, vel_depth)
