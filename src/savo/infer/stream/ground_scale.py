"""Metric scale from a known camera height (``savo infer --camera-height H``, ``savo adapt``).

A monocular model's depth and translations share one unknown scale. Where the camera
looks at a road (or any floor) from a known height, that scale follows from the depth:
:func:`savo.geometry.ground_plane.fit_ground_plane` finds the ground plane in each
frame's predicted depth (the lower part of the image back-projected with K, RANSAC with
the normal near the camera's y axis, then a least-squares refit) and the camera's
distance to it, ``h_t``, in model units. One factor for the whole stream,

    scale = H / median_t(h_t)    (over the frames with a valid fit),

multiplies every depth map and every translation, so the fitted ground lies ``H`` metres
below the camera in the median frame. :meth:`GroundScale.result` records the factor and
how well the fit held: frames fitted, the spread of the per-frame heights, inlier ratio,
relative residual and tilt of the plane normal (medians over the fitted frames).

:class:`DepthSpill` keeps the depth maps of a stream in a hidden temporary file until the
scale is known (memory does not grow with the length of the video).
"""

from __future__ import annotations

import logging
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from savo.errors import DataError

__all__ = ["GroundScale", "DepthSpill", "SPREAD_WARNING"]

log = logging.getLogger(__name__)

#: Relative spread of the per-frame heights above which the scale is reported as uncertain.
SPREAD_WARNING = 0.1


class GroundScale:
    """Per-frame ground-plane fits of a stream and the metric scale they give.

    Args:
        camera_height: the camera's height above the ground, metres (> 0).
        fit_kwargs: passed to :func:`~savo.geometry.ground_plane.fit_ground_plane`
            (window, tilt limit, inlier band, ...).
    """

    def __init__(self, camera_height: float, **fit_kwargs: Any):
        if not (isinstance(camera_height, (int, float)) and math.isfinite(camera_height) and camera_height > 0):
            raise ValueError(f"camera_height must be a positive number of metres, got {camera_height}")
        self.camera_height = float(camera_height)
        self.fit_kwargs = fit_kwargs
        self.heights: list[float] = []  # NaN where a frame has no valid fit
        self._quality: list[tuple[float, float, float]] = []  # (inlier ratio, residual, tilt) of valid fits

    def add(self, depth: np.ndarray, K: np.ndarray) -> float:
        """Fit the ground in one frame's (h, w) depth with its (3, 3) K (same size); returns
        the camera's distance to it in the depth's units (NaN when no plane was found)."""
        import torch

        from savo.geometry.ground_plane import fit_ground_plane

        d = np.asarray(depth, dtype=np.float64)
        K = np.asarray(K, dtype=np.float64)
        if d.ndim != 2 or K.shape != (3, 3):
            raise ValueError(f"GroundScale.add: expected depth (h, w) and K (3, 3), got {d.shape} and {K.shape}")
        fit = fit_ground_plane(
            torch.from_numpy(d)[None, None], torch.from_numpy(K)[None], seed=len(self.heights), **self.fit_kwargs
        )
        height = float(fit.height[0]) if bool(fit.valid[0]) else float("nan")
        self.heights.append(height)
        if bool(fit.valid[0]):
            self._quality.append((float(fit.inlier_ratio[0]), float(fit.residual[0]), float(fit.tilt_deg[0])))
        return height

    @property
    def scale(self) -> float | None:
        """``camera_height / median height`` over the fitted frames; None when none was fitted."""
        h = np.asarray(self.heights, dtype=np.float64)
        h = h[np.isfinite(h)]
        return float(self.camera_height / np.median(h)) if h.size else None

    def result(self) -> dict[str, Any]:
        """The summary entry: the scale and the quality of the fit (see the module docstring).

        Logs a warning when no frame (or under half of them) had a ground plane."""
        h = np.asarray(self.heights, dtype=np.float64)
        fitted = h[np.isfinite(h)]
        out: dict[str, Any] = {
            "camera_height_m": self.camera_height,
            "method": "per-frame RANSAC plane fit to the lower image (normal near the camera y axis), "
            "scale = camera_height / median height",
            "frames": int(h.size),
            "frames_fitted": int(fitted.size),
            "scale": self.scale,
        }
        if fitted.size == 0:
            out["problem"] = "no ground plane found in any frame; outputs are in model units (unscaled)"
            log.warning(
                "--camera-height: no ground plane found in any of the %d frames; the outputs stay in model units "
                "(is the lower part of the image road or floor? are the intrinsics right?)",
                h.size,
            )
            return out
        if fitted.size < 0.5 * h.size:
            log.warning(
                "--camera-height: a ground plane was found in only %d of %d frames; the scale %.4g rests on those",
                fitted.size,
                h.size,
                out["scale"],
            )
        med = float(np.median(fitted))
        q = np.asarray(self._quality, dtype=np.float64)
        p10, p90 = np.percentile(fitted, [10, 90])
        out.update(
            {
                "model_height": med,
                "model_height_p10_p90": [float(p10), float(p90)],
                # Median absolute deviation of the per-frame heights, relative to their median:
                # how much the scale of the depth wanders from frame to frame.
                "height_spread": float(np.median(np.abs(fitted - med)) / med),
                "inlier_ratio": float(np.median(q[:, 0])),
                "residual": float(np.median(q[:, 1])),
                "residual_note": "RMS distance of the inliers to the plane / the camera's distance to it",
                "tilt_deg": float(np.median(q[:, 2])),
            }
        )
        if out["height_spread"] > SPREAD_WARNING:
            log.warning(
                "--camera-height: the camera's height above the fitted ground varies by %.0f %% from frame to frame "
                "(median absolute deviation); the scale %.4g is uncertain",
                100.0 * out["height_spread"],
                out["scale"],
            )
        return out


class DepthSpill:
    """Float32 depth maps of a stream written to a file in ``folder``, read back in order once
    the scale is known; :meth:`close` removes the file.

    ``name`` None: a hidden temporary file of a unique name. A ``name`` gives a file that
    outlives the process (``savo infer --resume`` reopens it): ``keep`` frames of ``shape``
    of an existing file stay, anything after them (a frame cut short) is cut away.
    """

    def __init__(self, folder: str | Path, name: str | None = None, keep: int = 0, shape: tuple[int, int] | None = None):
        folder = Path(folder)
        try:
            folder.mkdir(parents=True, exist_ok=True)
            if name is None:
                fd, path = tempfile.mkstemp(prefix=".depth_spill.", suffix=".tmp", dir=folder)
            else:
                path = str(folder / name)
                fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise DataError(folder, f"cannot write here ({e.strerror or e})") from None
        self.path = Path(path)
        self.shape: tuple[int, int] | None = None if not keep else tuple(shape)
        self.count = 0
        if name is not None:
            self._keep(fd, keep)
        self._file = os.fdopen(fd, "ab")

    def _keep(self, fd: int, keep: int) -> None:
        """Cut the reopened file after its first ``keep`` frames (DataError when it is shorter)."""
        size = os.fstat(fd).st_size
        wanted = keep * 4 * int(np.prod(self.shape)) if keep else 0
        if size < wanted:
            os.close(fd)
            raise DataError(self.path, f"holds {size} bytes, fewer than the {keep} depth maps to keep ({wanted} bytes)")
        os.ftruncate(fd, wanted)
        self.count = keep

    def write(self, depth: np.ndarray) -> None:
        arr = np.ascontiguousarray(depth, dtype=np.float32)
        if self.shape is None:
            self.shape = arr.shape
        elif arr.shape != self.shape:
            raise ValueError(f"DepthSpill: frame of shape {arr.shape} after frames of {self.shape}")
        try:
            self._file.write(arr.tobytes())
        except OSError as e:
            raise DataError(self.path.parent, f"cannot write the temporary depth file ({e.strerror or e})") from None
        self.count += 1

    def frames(self) -> Iterator[np.ndarray]:
        """The depth maps in the order written, read one at a time (plain reads, not a
        memory map: the resident memory stays that of one map however long the stream)."""
        self._file.flush()
        if not self.count:
            return
        size = 4 * int(np.prod(self.shape))
        with open(self.path, "rb") as f:
            for i in range(self.count):
                data = f.read(size)
                if len(data) != size:
                    raise DataError(self.path, f"ends inside depth map {i} of {self.count} (the file was cut short)")
                yield np.frombuffer(data, dtype=np.float32).reshape(self.shape).copy()

    def close(self, remove: bool = True) -> None:
        """Close the file; remove it unless ``remove`` is False (kept for a later resume)."""
        if not self._file.closed:
            self._file.close()
        if remove:
            self.path.unlink(missing_ok=True)

    def __enter__(self) -> "DepthSpill":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
