"""Ground-truth depth from KITTI velodyne scans (the Eigen-split protocol) and the Eigen test list.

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
"""

from __future__ import annotations

import pickle
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from savo.errors import DataError

__all__ = [
    "EigenTestFrame",
    "load_velodyne_points",
    "project_velodyne_to_depth",
    "generate_depth_map",
    "generate_depth_map_object",
    "read_eigen_test_files",
    "split_file",
    "export_gt_depths",
    "save_gt_depths",
    "load_gt_depths",
]

SPLITS_DIR = Path(__file__).resolve().parents[1] / "data" / "splits"
#: ``--split`` names and the test-file lists they read (in ``savo/data/splits``).
SPLIT_FILES = {"eigen": "test_files_eigen.txt"}


def _read_calib(path: Path) -> dict[str, np.ndarray]:
    # The calib parser is shared with the data loaders (savo.io.kitti).
    from savo.io.kitti import read_calib_file

    return read_calib_file(path)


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
    cam2cam = _read_calib(cam2cam_path)
    velo2cam = _read_calib(velo2cam_path)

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
    calib = _read_calib(calib_file)
    P2 = _calib_entry(calib, "P2", 12, calib_file).reshape(3, 4)
    R0 = np.eye(4)
    R0[:3, :3] = _calib_entry(calib, "R0_rect", 9, calib_file).reshape(3, 3)
    Tr = np.eye(4)
    Tr[:3, :] = _calib_entry(calib, "Tr_velo_to_cam", 12, calib_file).reshape(3, 4)
    points = load_velodyne_points(velo_file)
    return project_velodyne_to_depth(points, P2 @ R0 @ Tr, image_shape, vel_depth)


# --------------------------------------------------------------------------- Eigen split


@dataclass(frozen=True)
class EigenTestFrame:
    """One line of a test-file list: ``date/drive``, frame number and camera (2 or 3)."""

    date: str
    drive: str
    frame: int
    cam: int = 2

    def velodyne_path(self, kitti_raw: Path) -> Path:
        return Path(kitti_raw) / self.date / self.drive / "velodyne_points" / "data" / f"{self.frame:010d}.bin"

    def image_path(self, kitti_raw: Path, ext: str = ".png") -> Path:
        return Path(kitti_raw) / self.date / self.drive / f"image_0{self.cam}" / "data" / f"{self.frame:010d}{ext}"


def split_file(split: str) -> Path:
    """The test-file list of a named split (``eigen``) shipped in ``savo/data/splits``."""
    if split not in SPLIT_FILES:
        raise DataError(None, f"unknown split {split!r}; known: {', '.join(SPLIT_FILES)}")
    path = SPLITS_DIR / SPLIT_FILES[split]
    if not path.is_file():
        raise DataError(path, f"split list of {split!r} is missing from the installation")
    return path


def read_eigen_test_files(path: str | Path) -> list[EigenTestFrame]:
    """Parse a test-file list in either community layout.

    - Monodepth2: ``2011_09_26/2011_09_26_drive_0002_sync 0000000069 l`` (``l``/``r``);
    - SfMLearner: ``2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png``.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "test-file list not found")
    frames: list[EigenTestFrame] = []
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split()
        try:
            if len(parts) in (2, 3):
                date, drive = parts[0].strip("/").split("/")[:2]
                frame = int(parts[1])
                side = parts[2] if len(parts) == 3 else "l"
                if side not in ("l", "r"):
                    raise ValueError(side)
                cam = 2 if side == "l" else 3
            elif len(parts) == 1:
                bits = parts[0].strip("/").split("/")
                date, drive, image_dir, frame_name = bits[0], bits[1], bits[2], bits[-1]
                cam = {"image_02": 2, "image_03": 3}[image_dir]
                frame = int(Path(frame_name).stem)
            else:
                raise ValueError(s)
        except (ValueError, IndexError, KeyError):
            raise DataError(
                path,
                f"line {n}: expected 'DATE/DRIVE FRAME l|r' or 'DATE/DRIVE/image_02/data/FRAME.png', got {s[:80]!r}",
            ) from None
        frames.append(EigenTestFrame(date, drive, frame, cam))
    if not frames:
        raise DataError(path, "test-file list is empty")
    return frames


def export_gt_depths(
    kitti_raw: str | Path,
    frames: Sequence[EigenTestFrame],
    vel_depth: bool = False,
    progress: Callable[[Iterable], Iterable] | None = None,
) -> list[np.ndarray]:
    """Project the velodyne scan of every test frame into its camera.

    All files are checked first: a missing calibration or scan raises one DataError that
    names them (up to 10, and how many in all), before any work is done.
    ``progress`` wraps the frame iterator (e.g. ``tqdm``).
    """
    kitti_raw = Path(kitti_raw)
    if not kitti_raw.is_dir():
        raise DataError(kitti_raw, "KITTI raw folder not found")
    missing: list[str] = []
    for calib in sorted({kitti_raw / f.date for f in frames}):
        for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt"):
            if not (calib / name).is_file():
                missing.append(str(calib / name))
    missing += [str(f.velodyne_path(kitti_raw)) for f in frames if not f.velodyne_path(kitti_raw).is_file()]
    if missing:
        shown = "\n  ".join(missing[:10])
        more = f"\n  ... and {len(missing) - 10} more" if len(missing) > 10 else ""
        raise DataError(kitti_raw, f"{len(missing)} file(s) of the split are missing:\n  {shown}{more}")
    it: Iterable[EigenTestFrame] = frames if progress is None else progress(frames)
    return [generate_depth_map(kitti_raw / f.date, f.velodyne_path(kitti_raw), f.cam, vel_depth) for f in it]


def save_gt_depths(path: str | Path, depths: Sequence[np.ndarray]) -> None:
    """Write depth maps as the community's ``gt_depths.npz``: key ``data``, atomically.

    Maps of one size are stacked into (N, H, W) float32; maps of different sizes (the Eigen
    split spans five calibration days with four image sizes) go into an object array.
    """
    from savo.utils.atomic import atomic_open

    depths = [np.asarray(d, dtype=np.float32) for d in depths]
    if len({d.shape for d in depths}) == 1:
        data = np.stack(depths)
    else:
        data = np.empty(len(depths), dtype=object)
        for i, d in enumerate(depths):
            data[i] = d
    with atomic_open(path, "wb") as f:
        np.savez_compressed(f, data=data)


def load_gt_depths(path: str | Path) -> list[np.ndarray]:
    """Read a ``gt_depths.npz`` (key ``data``; stacked or object array) as a list of (H, W) maps.

    Object arrays need pickle: only load ground-truth files you trust.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "ground-truth depth file not found")
    try:
        with np.load(path, allow_pickle=True, encoding="latin1") as npz:
            if "data" not in npz.files:
                raise DataError(path, f"no 'data' array in the file (keys: {', '.join(npz.files) or 'none'})")
            data = npz["data"]
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, pickle.UnpicklingError) as e:
        raise DataError(path, f"cannot read ground-truth depths ({e})") from None
    maps = [np.asarray(d, dtype=np.float32) for d in data]
    for i, d in enumerate(maps):
        if d.ndim != 2:
            raise DataError(path, f"map {i} has shape {d.shape}, expected (H, W)")
    return maps
