"""The intrinsics of a ``savo infer`` input: from a calib file or ``--fx/--fy/--cx/--cy``,
checked against the frames they are for."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from savo.errors import DataError, SavoError

__all__ = ["resolve_camera", "fit_intrinsics"]

log = logging.getLogger(__name__)


def resolve_camera(
    calib: str | Path | None,
    fx: float | None,
    fy: float | None,
    cx: float | None,
    cy: float | None,
    image_hw: tuple[int, int],
    check: bool = True,
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(K (3, 3), lens distortion coefficients or None) of the input frames (native size
    ``image_hw``) from a calib file or fx/fy/cx/cy.

    ``calib``: a KITTI calib file (P2 / P_rect_02, else P0 / P_rect_00, or K; an optional ``D``
    line), an OpenCV / ROS YAML file or 9 / 12 numbers (:mod:`savo.io.camera_file`). ``fy``
    defaults to ``fx``, ``cx`` / ``cy`` to the image centre ``(w-1)/2``, ``(h-1)/2``. Neither:
    (None, None) (inference runs without K). With ``check``, K must fit frames of ``image_hw``
    (:func:`fit_intrinsics`: a calib file that states another image size of the same shape is
    rescaled with a warning) and the distortion must not fold the frames over
    (:func:`savo.geometry.lens.check_distortion`).
    """
    manual = [v is not None for v in (fx, fy, cx, cy)]
    if calib is not None and any(manual):
        raise SavoError("give either --calib FILE or --fx/--fy/--cx/--cy, not both")
    if calib is not None:
        from savo.data.folder import read_camera

        camera = read_camera(calib)
        if not check:
            return camera.K, camera.distortion
        K = fit_intrinsics(camera.K, image_hw, calib, camera.image_wh)
        if camera.distortion is not None:
            from savo.geometry.lens import check_distortion  # lazy: the lens module loads OpenCV when used

            try:
                check_distortion(K, camera.distortion, image_hw)
            except ValueError as e:
                raise DataError(calib, str(e)) from None
        return K, camera.distortion
    if not any(manual):
        return None, None
    if fx is None:
        raise SavoError("--fy/--cx/--cy need --fx too")
    h, w = image_hw
    fy = fx if fy is None else fy
    cx = (w - 1) / 2.0 if cx is None else cx
    cy = (h - 1) / 2.0 if cy is None else cy
    values = (fx, fy, cx, cy)
    if not all(math.isfinite(v) for v in values) or fx <= 0 or fy <= 0:
        raise SavoError(f"intrinsics must be finite with fx, fy > 0, got fx={fx} fy={fy} cx={cx} cy={cy}")
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return (fit_intrinsics(K, image_hw, "--fx/--fy/--cx/--cy") if check else K), None


def fit_intrinsics(K: np.ndarray, image_hw: tuple[int, int], where, stated_wh: tuple[int, int] | None = None) -> np.ndarray:
    """K checked against frames of ``image_hw`` (h, w); DataError naming ``where`` otherwise.

    - the calib file states another image size (``stated_wh``) of the same aspect ratio
      (within 1 %): K is scaled to the frames, with a warning (a calibration of the full-size
      camera for downscaled frames); another aspect ratio (a crop?): an error;
    - the principal point outside the frames: an error (a calibration for another image size);
    - a focal length that is zero, negative or not finite: an error.
    """
    K = np.asarray(K, dtype=np.float64).copy()
    h, w = image_hw
    if not (np.isfinite(K).all() and K[0, 0] > 0 and K[1, 1] > 0):
        raise DataError(where, f"the focal lengths must be positive, got fx={K[0, 0]:g} fy={K[1, 1]:g}")
    if stated_wh is not None and tuple(stated_wh) != (w, h):
        sw, sh = stated_wh
        if abs((w / sw) / (h / sh) - 1.0) > 0.01:
            raise DataError(
                where, f"is the calibration of {sw}x{sh} images, the frames are {w}x{h} (another aspect ratio: "
                "cropped?); give the calibration of these frames"
            )
        K[0] *= w / sw
        K[1] *= h / sh
        log.warning("%s: the calibration is for %dx%d images, the frames are %dx%d: K scaled by %.4g", where, sw, sh, w, h, w / sw)
    cx, cy = K[0, 2], K[1, 2]
    if not (0.0 <= cx <= w - 1 and 0.0 <= cy <= h - 1):
        raise DataError(
            where,
            f"the principal point ({cx:.1f}, {cy:.1f}) lies outside the {w}x{h} frames: a calibration for another "
            f"image size (about {2 * cx + 1:.0f}x{2 * cy + 1:.0f} if centred)? give the calibration of these frames",
        )
    return K
