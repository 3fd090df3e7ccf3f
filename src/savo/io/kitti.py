"""Readers of KITTI calibration files, images, depth maps and timestamps.

Calibration files are ``key: numbers`` lines:

- odometry ``sequences/XX/calib.txt``: ``P0:`` .. ``P3:`` (3x4 rectified projection
  matrices of cameras 0-3, row-major) and ``Tr:`` (velodyne to camera 0);
- object benchmark ``calib/XXXXXX.txt``: ``P0:`` .. ``P3:``, ``R0_rect:``, ``Tr_velo_to_cam:``,
  ``Tr_imu_to_velo:``;
- raw ``calib_cam_to_cam.txt`` (``K_0i``, ``P_rect_0i``, ...), ``calib_velo_to_cam.txt``
  and ``calib_imu_to_velo.txt``, which also hold a non-numeric ``calib_time:`` line.

Depth PNGs use the KITTI depth benchmark format: 16-bit grey, metres x 256, 0 = no depth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from savo.errors import DataError
from savo.utils.atomic import atomic_save_image

__all__ = [
    "read_calib_file",
    "read_odometry_calib",
    "intrinsics_from_calib",
    "read_image",
    "image_colour",
    "read_grey",
    "read_depth_png",
    "write_depth_png",
    "read_times",
    "DEPTH_PNG_SCALE",
]

#: KITTI depth PNGs store ``round(depth_in_metres * 256)`` as uint16.
DEPTH_PNG_SCALE = 256.0

# Camera name -> calibration keys that hold its 3x4 rectified projection matrix, in the
# order tried: odometry/object benchmark files, then raw calib_cam_to_cam.txt.
_CAMERA_KEYS = {
    "image_0": ("P0", "P_rect_00"),
    "image_1": ("P1", "P_rect_01"),
    "image_2": ("P2", "P_rect_02"),
    "image_3": ("P3", "P_rect_03"),
}


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _require_file(path: Path, what: str) -> None:
    if not path.exists():
        raise DataError(path, f"{what} not found")
    if not path.is_file():
        raise DataError(path, f"{what} is not a regular file")


def read_calib_file(path: str | Path) -> dict[str, np.ndarray]:
    """Read a KITTI calibration file into ``{key: float64 1-D array}``.

    A line is ``key: v1 v2 ...``. Lines whose value does not start with a number (such
    as ``calib_time: 09-Jan-2012 13:57:47``) and blank lines are skipped; a line whose
    value starts with a number must consist of numbers only.

    Raises:
        DataError: the file is missing or unreadable, a line has no ``key:``, a numeric
            line holds a non-number, or the file holds no numeric entry.
    """
    path = Path(path)
    _require_file(path, "calibration file")
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(path, f"cannot read calibration file: {exc}") from exc
    calib: dict[str, np.ndarray] = {}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        key, sep, value = line.partition(":")
        key = key.strip()
        if not sep or not key or " " in key:
            raise DataError(path, f"line {lineno}: expected 'key: numbers', got {line[:60]!r}")
        tokens = value.split()
        if not tokens or not _is_number(tokens[0]):
            continue  # a non-numeric entry such as calib_time
        bad = [tok for tok in tokens if not _is_number(tok)]
        if bad:
            raise DataError(path, f"line {lineno} ({key}): not a number: {bad[0]!r}")
        numbers = np.array([float(tok) for tok in tokens], dtype=np.float64)
        if not np.all(np.isfinite(numbers)):
            raise DataError(path, f"line {lineno} ({key}): contains NaN or infinite values")
        calib[key] = numbers
    if not calib:
        raise DataError(path, "no 'key: numbers' entries; is this a KITTI calibration file?")
    return calib


def _as_matrix(path: Path, key: str, values: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    if values.size != shape[0] * shape[1]:
        raise DataError(path, f"{key} must have {shape[0] * shape[1]} numbers ({shape[0]}x{shape[1]}), got {values.size}")
    return values.reshape(shape)


def read_odometry_calib(path: str | Path) -> dict[str, np.ndarray]:
    """Read an odometry (or object benchmark) calib file.

    Returns every entry of :func:`read_calib_file`, with ``P0`` .. ``P3`` and ``Tr``
    (when present) reshaped to (3, 4), ``R0_rect`` to (3, 3), and ``Tr_velo_to_cam``
    / ``Tr_imu_to_velo`` to (3, 4). Raises DataError when a matrix has the wrong count
    of numbers or when none of ``P0`` .. ``P3`` is present.
    """
    path = Path(path)
    calib = read_calib_file(path)
    shapes = {f"P{i}": (3, 4) for i in range(4)}
    shapes.update({"Tr": (3, 4), "Tr_velo_to_cam": (3, 4), "Tr_imu_to_velo": (3, 4), "R0_rect": (3, 3)})
    out = dict(calib)
    for key, shape in shapes.items():
        if key in calib:
            out[key] = _as_matrix(path, key, calib[key], shape)
    if not any(f"P{i}" in out for i in range(4)):
        raise DataError(path, "no projection matrix P0..P3 found; is this an odometry calib.txt?")
    return out


def intrinsics_from_calib(path: str | Path, camera: str = "image_2") -> np.ndarray:
    """(3, 3) float64 intrinsics K of ``camera`` (``image_0`` .. ``image_3``) from a calib file.

    K is the left 3x3 block of the camera's rectified projection matrix: ``P<i>`` in
    odometry / object benchmark files, ``P_rect_0<i>`` in raw ``calib_cam_to_cam.txt``.
    Raises DataError naming the file when that matrix is missing or malformed.
    """
    path = Path(path)
    if camera not in _CAMERA_KEYS:
        raise DataError(path, f"unknown camera {camera!r}; choose one of {', '.join(_CAMERA_KEYS)}")
    calib = read_calib_file(path)
    for key in _CAMERA_KEYS[camera]:
        if key in calib:
            P = _as_matrix(path, key, calib[key], (3, 4))
            K = P[:, :3].copy()
            if K[0, 0] <= 0 or K[1, 1] <= 0 or abs(K[2, 2] - 1.0) > 1e-6:
                raise DataError(path, f"{key} does not look like a projection matrix (fx, fy > 0, P[2,2] = 1)")
            return K
    keys = " or ".join(_CAMERA_KEYS[camera])
    raise DataError(path, f"no projection matrix for {camera} ({keys}) in this calibration file")


def _imread(path: str | Path, flags: int, what: str) -> np.ndarray:
    import cv2

    path = Path(path)
    _require_file(path, what)
    # imdecode from bytes: unlike imread it handles non-ASCII paths on every platform.
    data = np.fromfile(str(path), dtype=np.uint8)
    img = cv2.imdecode(data, flags) if data.size else None
    if img is None:
        raise DataError(path, f"cannot decode {what} (not an image or corrupt)")
    return img


def image_colour(path: str | Path) -> str | None:
    """``"grey"`` or ``"colour"`` as an image file's header says (PNG colour type, JPEG
    component count, PGM/PPM magic), without decoding it; None for other formats or an
    unreadable header. :func:`read_image` replicates grey to 3 channels, so a stream that
    mixes both can only be told apart here."""
    try:
        with open(path, "rb") as f:
            head = f.read(32)
            if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR" and len(head) >= 26:
                return "grey" if head[25] in (0, 4) else "colour"  # 0 grey, 4 grey+alpha
            if head[:2] in (b"P2", b"P5"):
                return "grey"
            if head[:2] in (b"P3", b"P6"):
                return "colour"
            if head[:2] == b"\xff\xd8":
                return _jpeg_colour(f)
    except OSError:
        return None
    return None


def _jpeg_colour(f) -> str | None:
    """Walk the JPEG markers to the frame header (SOFn) and read its component count."""
    f.seek(2)
    for _ in range(256):
        marker = f.read(2)
        if len(marker) < 2 or marker[0] != 0xFF:
            return None
        kind = marker[1]
        if kind == 0xFF:  # fill byte before a marker
            f.seek(-1, 1)
            continue
        if kind in (0xD8, 0x01) or 0xD0 <= kind <= 0xD7:
            continue  # markers without a length
        size = f.read(2)
        if len(size) < 2:
            return None
        length = int.from_bytes(size, "big")
        if kind in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF):
            frame = f.read(6)  # precision, height (2), width (2), components
            return None if len(frame) < 6 else ("grey" if frame[5] == 1 else "colour")
        f.seek(length - 2, 1)
    return None


def read_image(path: str | Path) -> np.ndarray:
    """Read an image as uint8 (H, W, 3) RGB; grey images are replicated to 3 channels.

    16-bit images (PNG, TIFF) are read scaled to 8 bits (value / 256, as OpenCV converts
    them); an alpha channel is dropped."""
    import cv2

    img = _imread(path, cv2.IMREAD_COLOR, "image")  # BGR, grey replicated
    return np.ascontiguousarray(img[:, :, ::-1])


def read_grey(path: str | Path) -> np.ndarray:
    """Read an image as uint8 (H, W) grey (colour images are converted, as OpenCV does)."""
    import cv2

    return _imread(path, cv2.IMREAD_GRAYSCALE, "image")


def read_depth_png(path: str | Path) -> np.ndarray:
    """Read a KITTI depth PNG (uint16, metres x 256, 0 = no depth) as float32 (H, W) metres."""
    import cv2

    path = Path(path)
    raw = _imread(path, cv2.IMREAD_UNCHANGED, "depth PNG")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise DataError(
            path,
            f"not a KITTI depth PNG: expected a 16-bit single-channel image, got {raw.dtype} with shape {raw.shape}",
        )
    return raw.astype(np.float32) / np.float32(DEPTH_PNG_SCALE)


def write_depth_png(path: str | Path, depth: np.ndarray, fsync: bool = True) -> None:
    """Write (H, W) depth in metres as a KITTI depth PNG, atomically (``fsync``: flushed to
    the disk before the rename, :func:`savo.utils.atomic.atomic_open`).

    Pixels that are not finite or not positive are written as 0 (no depth); positive
    depths are stored as ``round(depth * 256)``, at least 1 and at most 65535
    (so depths beyond 255.996 m are clipped).
    """
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise DataError(path, "a depth map must be written as .png")
    depth = np.asarray(depth)
    # float32 maps stay float32: times 256 (a power of two) and rounding are exact in it, so
    # the codes are those of float64, at half the memory traffic of a native-size map.
    depth = depth.astype(np.float32 if depth.dtype == np.float32 else np.float64, copy=False)
    if depth.ndim == 3 and depth.shape[0] == 1:
        depth = depth[0]
    if depth.ndim != 2:
        raise DataError(path, f"depth must have shape (H, W), got {depth.shape}")
    has_depth = np.isfinite(depth) & (depth > 0)
    scaled = np.multiply(depth, DEPTH_PNG_SCALE, out=np.zeros_like(depth), where=has_depth)
    np.clip(np.round(scaled, out=scaled), 1, 65535, out=scaled)
    encoded = scaled.astype(np.uint16)
    encoded[~has_depth] = 0
    atomic_save_image(path, encoded, fsync=fsync)


def read_times(path: str | Path) -> np.ndarray:
    """Read a KITTI ``times.txt`` (one timestamp in seconds a line) as float64 (N,)."""
    path = Path(path)
    _require_file(path, "timestamps file")
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(path, f"cannot read timestamps file: {exc}") from exc
    times = []
    for lineno, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        tokens = line.split()
        if len(tokens) != 1 or not _is_number(tokens[0]):
            raise DataError(path, f"line {lineno}: expected one timestamp, got {line[:60]!r}")
        times.append(float(tokens[0]))
    out = np.asarray(times, dtype=np.float64)
    if not np.all(np.isfinite(out)):
        raise DataError(path, "timestamps contain NaN or infinite values")
    return out
