"""Self-calibration of an input (``savo calibrate``, and ``savo infer`` without intrinsics):
the warm-up of :mod:`savo.infer.engine.self_calibration` over the first frames of a video,
an image folder or a live source, and the check of given intrinsics against the video."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from savo.errors import DataError
from savo.infer.engine.self_calibration import Calibration, calibrate_frames
from savo.infer.engine.threads import one_blas_thread

__all__ = ["calibrate_input", "check_given_intrinsics", "prior_metres_note", "DISAGREEMENT"]

log = logging.getLogger(__name__)

#: Given intrinsics whose focal length differs from an observed estimate by more than this
#: factor get a warning (10 % off costs 4-5x in rotation error where the camera turns).
DISAGREEMENT = 1.10


def prior_metres_note(camera_height: float | None) -> str:
    """What the warning that the prior focal length is used adds for a metric run: the road
    gives metres through the focal length (a road depth is ``f h / (v - cy)``), so a prior
    ``k`` times the true focal length makes the path ``k`` times as long; "" without
    ``--camera-height`` (no metres are claimed)."""
    if camera_height is None:
        return ""
    return " (and for true metres: with --camera-height the path's length scales with the focal length)"


def calibrate_input(
    spec: str | Path, *, max_frames: int = 300, fps: float | None = None, read_timeout: float = 10.0,
    lens: tuple[np.ndarray, np.ndarray] | None = None, **kwargs
) -> Calibration:
    """The intrinsics of an input from its first ``max_frames`` frames (fewer where the
    estimate is settled sooner: :func:`savo.infer.engine.self_calibration.calibrate_frames`,
    whose keyword arguments ``kwargs`` go to). ``lens``: (K, distortion coefficients) of
    the frames' native size: the frames are undistorted first (:mod:`savo.geometry.lens`)."""
    from savo.data.flow import to_grey
    from savo.geometry.lens import undistort_image, undistortion_maps
    from savo.infer.stream.sources import Frame, open_source

    source = open_source(spec, max_frames=max_frames, fps=fps, read_timeout=read_timeout)
    maps = None

    def greys():
        """The frames up to the first the stream rejects (another size, grey among colour):
        the run that follows reports it at its place, after writing the frames before it."""
        frames = source.stream()
        while True:
            try:
                frame = next(frames)
            except (StopIteration, DataError):
                return
            if isinstance(frame, Frame):  # an unreadable file is skipped here as in the run
                grey = to_grey(frame.image)
                if lens is not None:
                    nonlocal maps
                    maps = undistortion_maps(lens[0], lens[1], grey.shape) if maps is None else maps
                    grey = undistort_image(grey, maps)
                yield grey

    try:
        with one_blas_thread():
            return calibrate_frames(greys(), max_frames=max_frames, **kwargs)
    except ValueError as e:
        raise DataError(spec, f"cannot calibrate: {e}") from None


def check_given_intrinsics(K_given: np.ndarray, calibration: Calibration, where: str) -> str | None:
    """A warning's text where the video shows a focal length that disagrees with the given
    one by more than :data:`DISAGREEMENT` (None where it agrees or the video does not show it);
    the warning is logged."""
    est = calibration.estimate
    if not est.observed:
        return None
    f_given, f_est = float(K_given[0, 0]), float(calibration.K[0, 0])
    ratio = f_given / f_est
    if max(ratio, 1.0 / ratio) <= DISAGREEMENT:
        return None
    text = (
        f"{where}: the given focal length {f_given:.1f} px differs from the one the video shows, "
        f"{f_est:.1f} px (+-{100 * est.sd_log_f:.1f} %, {est.windows} windows): check the calibration "
        "(another camera, another image size, a crop or a zoom?)"
    )
    log.warning(text)
    return text
