"""Camera calibration files: the intrinsics K of a camera and, where the file gives them, its
lens distortion coefficients and the image size they were made for.

Formats read by :func:`read_camera_file`:

- **KITTI calib files** (``key: numbers`` lines, :func:`savo.io.kitti.read_calib_file`): K is
  the left 3x3 block of ``P2`` / ``P_rect_02`` (the colour camera), else ``P0`` /
  ``P_rect_00``; or a ``K:`` line of 9 numbers. An optional ``D:`` line gives distortion
  coefficients in OpenCV's order (below); ``S_rect_02`` / ``S_rect_00`` the image size.
  (KITTI's own ``D_02`` belongs to the unrectified camera and ``P_rect_02`` to the
  rectified images, which have no distortion: it is not read.)
- **OpenCV and ROS YAML** (``.yaml`` / ``.yml``): OpenCV's ``FileStorage`` output
  (``%YAML:1.0``, ``camera_matrix`` and ``distortion_coefficients`` as ``!!opencv-matrix``)
  and ROS ``camera_info`` files (``camera_matrix: {rows, cols, data}``,
  ``distortion_coefficients: {data}``, ``distortion_model``, ``image_width``,
  ``image_height``). Fisheye (``equidistant``) models are refused: they need another
  undistortion.
- **Plain numbers**: 9 (a 3x3 K) or 12 (a 3x4 P), no distortion.

Distortion coefficients follow OpenCV's pinhole model: ``(k1, k2, p1, p2[, k3[, k4, k5, k6
[, s1, s2, s3, s4[, tx, ty]]]])``: 4, 5, 8, 12 or 14 numbers, on normalised image
coordinates (so they do not depend on the image size). All zero is no distortion.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from savo.errors import DataError

__all__ = ["CameraFile", "read_camera_file", "DISTORTION_COUNTS"]

#: The lengths of OpenCV's distortion vectors.
DISTORTION_COUNTS = (4, 5, 8, 12, 14)

_KITTI_CAMERAS = ("image_2", "image_0")


@dataclass(frozen=True)
class CameraFile:
    """What a calibration file says.

    Attributes:
        K: (3, 3) float64 intrinsics.
        distortion: (n,) float64 OpenCV distortion coefficients, None when the file gives
            none (or all zero).
        image_wh: (width, height) the calibration was made for, None when the file does not say.
    """

    K: np.ndarray
    distortion: np.ndarray | None = None
    image_wh: tuple[int, int] | None = None


def read_camera_file(path: str | Path) -> CameraFile:
    """K, the distortion coefficients and the image size of a calibration file (the formats
    of the module docstring).

    Raises:
        DataError: the file is missing or unreadable, or it holds no usable K, or malformed
            distortion coefficients; the message names the file and what is wrong.
    """
    path = Path(path).expanduser()
    if not path.is_file():
        raise DataError(path, "calibration file not found")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(path, f"cannot read calibration file ({e})") from None
    if path.suffix.lower() in (".yaml", ".yml") or text.lstrip().startswith("%YAML"):
        return _yaml_file(path, text)
    if ":" in text:
        return _kitti_file(path)
    try:
        values = np.array([float(t) for t in text.replace(",", " ").split()], dtype=np.float64)
    except ValueError:
        raise DataError(path, "expected a KITTI calib file, an OpenCV / ROS YAML file or 9 (K) / 12 (P) numbers") from None
    if values.size not in (9, 12):
        raise DataError(path, f"expected 9 numbers (a 3x3 K) or 12 (a 3x4 P), found {values.size}")
    return CameraFile(_checked_K(path, values.reshape(3, -1)[:, :3].copy()))


def _checked_K(path: Path, K: np.ndarray) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    if not (np.isfinite(K).all() and K[0, 0] > 0 and K[1, 1] > 0 and abs(K[2, 2] - 1.0) < 1e-6 and not K[2, :2].any()):
        raise DataError(path, f"does not look like intrinsics (need fx, fy > 0 and last row 0 0 1): {K.tolist()}")
    return K


def _checked_distortion(path: Path, values, where: str) -> np.ndarray | None:
    try:
        d = np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise DataError(path, f"{where}: the distortion coefficients are not numbers") from None
    if d.size == 0 or not d.any():
        return None
    if d.size not in DISTORTION_COUNTS:
        raise DataError(
            path, f"{where}: {d.size} distortion coefficients; OpenCV's model has "
            f"{', '.join(map(str, DISTORTION_COUNTS))} (k1 k2 p1 p2 [k3 ...])"
        )
    if not np.isfinite(d).all():
        raise DataError(path, f"{where}: the distortion coefficients contain NaN or infinite values")
    return d


def _kitti_file(path: Path) -> CameraFile:
    from savo.io.kitti import intrinsics_from_calib, read_calib_file

    calib = read_calib_file(path)
    K = None
    if "K" in calib:
        if calib["K"].size != 9:
            raise DataError(path, f"K must have 9 numbers (3x3), got {calib['K'].size}")
        K = _checked_K(path, calib["K"].reshape(3, 3))
    else:
        for camera in _KITTI_CAMERAS:
            try:
                K = intrinsics_from_calib(path, camera)
                break
            except DataError as e:
                if "no projection matrix" not in e.problem:
                    raise  # a P2 (or P0) line that is there but malformed: never another camera's K
    if K is None:
        raise DataError(
            path,
            "no P2 / P_rect_02 (colour camera) and no P0 / P_rect_00 line (nor a K line): expected a KITTI calib "
            "file with one of them (12 numbers each, K 9), an OpenCV / ROS YAML file, or a file of 9 (K) / 12 (P) numbers",
        )
    distortion = _checked_distortion(path, calib["D"], "D") if "D" in calib else None
    size = None
    for key in ("S_rect_02", "S_rect_00", "S"):
        if key in calib and calib[key].size == 2:
            size = int(round(calib[key][0])), int(round(calib[key][1]))
            break
    return CameraFile(K, distortion, size)


def _matrix(path: Path, node, key: str) -> np.ndarray:
    """A ``{rows, cols, data}`` node (OpenCV, ROS) or a plain list."""
    data = node.get("data") if isinstance(node, dict) else node
    try:
        values = np.asarray(data, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise DataError(path, f"{key}: expected a list of numbers (or rows, cols, data)") from None
    return values


def _yaml_file(path: Path, text: str) -> CameraFile:
    import yaml

    # OpenCV's FileStorage writes a "%YAML:1.0" directive and "!!opencv-matrix" tags, which
    # a YAML 1.1 reader refuses; without them the file is plain YAML with the same keys.
    cleaned = re.sub(r"^%YAML[: ]\d\.\d\s*$", "", text, count=1, flags=re.M)
    cleaned = re.sub(r"!!opencv-(matrix|nd-matrix)", "", cleaned)
    cleaned = re.sub(r"^---\s*$", "", cleaned, flags=re.M)
    try:
        doc = yaml.safe_load(cleaned)
    except yaml.YAMLError as e:
        raise DataError(path, f"not a readable YAML calibration file ({str(e).splitlines()[0]})") from None
    if not isinstance(doc, dict):
        raise DataError(path, "a YAML calibration file must be a mapping with camera_matrix (OpenCV / ROS)")
    node = next((doc[k] for k in ("camera_matrix", "K", "cameraMatrix") if k in doc), None)
    if node is None:
        raise DataError(path, f"no camera_matrix in this YAML file (keys: {', '.join(map(str, doc))})")
    values = _matrix(path, node, "camera_matrix")
    if values.size != 9:
        raise DataError(path, f"camera_matrix must have 9 numbers (3x3), got {values.size}")
    K = _checked_K(path, values.reshape(3, 3))
    model = str(doc.get("distortion_model", "plumb_bob")).lower()
    if model in ("equidistant", "fisheye", "kannala_brandt"):
        raise DataError(path, f"distortion_model {model!r} (a fisheye lens) is not supported: undistort the video first "
                        "or give a pinhole calibration (plumb_bob / rational_polynomial)")
    dnode = next((doc[k] for k in ("distortion_coefficients", "D", "dist_coeffs", "distCoeffs") if k in doc), None)
    distortion = None if dnode is None else _checked_distortion(path, _matrix(path, dnode, "distortion_coefficients"),
                                                                "distortion_coefficients")
    size = None
    w, h = doc.get("image_width"), doc.get("image_height")
    if isinstance(w, (int, float)) and isinstance(h, (int, float)) and w > 0 and h > 0:
        size = int(w), int(h)
    return CameraFile(K, distortion, size)
