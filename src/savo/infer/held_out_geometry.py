"""How well a checkpoint's networks agree with the geometry on the frames ``savo adapt`` held
out of training: a check that the adaptation generalised, not only that it fitted.

:func:`network_against_geometry` runs the online engine (:class:`savo.infer.engine.odometry.Odometry`,
the geometric pose and the depth fusion, no keyframe refinement) over the held-out frames
and compares, frame by frame, what the networks give alone with what the geometry makes of
the same frames:

- **pose**: on each step the geometric stage took itself (source ``geometric``), the angle of
  the rotation between the network's step and the geometric one (degrees) and the angle
  between their translation directions (degrees; the lengths are in different units);
- **depth**: the network's map (bilinearly to the native size, median-scaled to the fused
  map) against the fused map (the learned depth corrected by the triangulated points, the
  carried measurements and the road), the mean ``|log|`` ratio over the pixels: zero where
  the geometry had nothing to correct.

The medians over the frames are returned (None where no step or map qualifies).
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["network_against_geometry", "MAX_FRAMES"]

#: Frames measured at most (the first of the held-out ones): two engine passes over the last
#: 10 % of a long video would cost minutes; 300 frames are 10 s of a 30 fps video.
MAX_FRAMES = 300


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float | None:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na <= 0 or nb <= 0:
        return None
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b) / (na * nb), -1.0, 1.0))))


def _median(values: list[float]) -> float | None:
    return None if not values else round(float(np.median(values)), 5)


def network_against_geometry(
    checkpoint: str | Path, source, start: int, K: np.ndarray, *, distortion=None, device: str = "cpu",
    camera_height: float | None = None, max_frames: int | None = MAX_FRAMES,
) -> dict[str, Any]:
    """The agreement of ``checkpoint``'s networks with the geometry on the frames of
    ``source`` (:func:`savo.infer.stream.sources.open_source`) from ``start`` on, at most
    ``max_frames`` of them (None: all).

    Args:
        K: (3, 3) intrinsics of the native frames; ``distortion``: the lens's OpenCV
            coefficients (the frames are undistorted first), None for a pinhole camera.
        camera_height: metres above the road, as the run's (None: the depth's units).
    Returns:
        ``rotation_deg``, ``translation_direction_deg`` (medians over the geometric steps),
        ``depth_log_l1`` (median over the frames with a fused map), ``steps``, ``frames``.
    """
    import cv2

    from savo.geometry.two_view import rotation_angle_deg
    from savo.infer.engine.odometry import Odometry
    from savo.infer.engine.threads import give_geometry_a_core
    from savo.infer.stream.sources import Frame

    vo = Odometry.from_checkpoint(checkpoint, device, K=np.asarray(K, dtype=np.float64), distortion=distortion,
                                  camera_height=camera_height, refine=False, check_intrinsics=False, self_calibrate=False)
    rotation, direction, depth = [], [], []
    frames = 0
    with give_geometry_a_core(vo.device.type == "cpu"), contextlib.closing(vo):
        for item in source.stream(start):
            if max_frames is not None and frames >= max_frames:
                break
            if not isinstance(item, Frame):
                continue
            r = vo.process(item.image)
            frames += 1
            if r.pose_source == "geometric" and r.network_relative is not None and r.relative is not None:
                rotation.append(rotation_angle_deg(r.network_relative[:3, :3].T @ r.relative[:3, :3]))
                d = _angle_deg(r.network_relative[:3, 3], r.relative[:3, 3])
                if d is not None:
                    direction.append(d)
            if r.depth_source == "fused":
                fused = np.asarray(r.depth_native, dtype=np.float64)
                net = cv2.resize(np.asarray(r.depth, dtype=np.float32), (fused.shape[1], fused.shape[0]),
                                 interpolation=cv2.INTER_LINEAR).astype(np.float64)
                ok = np.isfinite(fused) & (fused > 0) & np.isfinite(net) & (net > 0)
                if ok.any():
                    ratio = np.log(net[ok]) - np.log(fused[ok])
                    depth.append(float(np.mean(np.abs(ratio - np.median(ratio)))))
    return {"rotation_deg": _median(rotation), "translation_direction_deg": _median(direction),
            "depth_log_l1": _median(depth), "steps": len(rotation), "frames": frames}
