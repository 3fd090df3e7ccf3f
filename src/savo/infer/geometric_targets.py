"""The geometric stage's targets of one video, for ``savo adapt`` (:mod:`savo.data.targets`).

:func:`compute_targets` runs the online engine (:class:`savo.infer.engine.odometry.Odometry`,
the geometric pose and the depth fusion, ``camera_height`` when given) with the checkpoint the
adaptation starts from over every frame of the input, and keeps per frame:

- the step ``T_{t-1}_t`` as the engine chains it, with the weight ``min(1, inliers / INLIER_REF)``
  where the geometric stage took the step itself (source ``geometric``; a ``fallback:*`` step
  is the network's own pose and ``stationary`` / ``rotation`` steps have no measured
  translation: weight 0);
- the log of the depth stage's measured depth and its sigma (triangulated with the parallax and
  forward-backward checks, carried from the previous frames; :attr:`Odometry.depth_measurements`),
  nothing for a frame the stage did not fuse.

The targets are in the trajectory's units (metres with ``camera_height``); the file also keeps
the stream's metres per model unit (the road's factor), with which a dataset can give them in
the network's own units (``data.geometry_targets_units``, :mod:`savo.data.targets`). The file is written
atomically and reused when its record (input, checkpoint, intrinsics, camera height, flow)
matches.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from savo.data.targets import INLIER_REF, GeometricTargets, save_targets

__all__ = ["compute_targets", "MIN_CONFIDENT_STEPS", "targets_identity"]

log = logging.getLogger(__name__)

#: Fewer confident geometric steps than this: the video adapts with the paper's losses alone.
MIN_CONFIDENT_STEPS = 8


def targets_identity(input_path: str | Path, checkpoint: str | Path, K: np.ndarray | None, camera_height: float | None,
                     fps: float | None, fine_flow: bool = False) -> dict[str, Any]:
    """What a targets file was computed from (a cached file is reused only when it matches)."""
    return {
        "flow": "fine" if fine_flow else "preset",
        # Each pair's flow starts from the last pair's (geometric_pose.pair_flows): a file of
        # the flows from zero (before that) has other depths and is computed again.
        "flow_start": "last pair",
        "input": str(Path(input_path).expanduser().resolve()),
        "checkpoint": str(Path(checkpoint).expanduser().resolve()),
        "K": None if K is None else np.round(np.asarray(K, dtype=np.float64), 6).tolist(),
        "camera_height": camera_height,
        "fps": fps,
    }


def compute_targets(
    input_path: str | Path,
    out_path: str | Path,
    checkpoint: str | Path,
    K: np.ndarray | None,
    *,
    camera_height: float | None = None,
    fps: float | None = None,
    device: str = "cpu",
    distortion: np.ndarray | None = None,
    fine_flow: bool = False,
) -> tuple[GeometricTargets, dict[str, Any]]:
    """(the targets, their record for the summary): computed into ``out_path``, or read from it
    when it holds the targets of the same input, checkpoint, intrinsics, camera height and flow.

    ``K``: (3, 3) intrinsics of the frames at their native size (None: the engine's
    self-calibration, whose warm-up frames have no geometric step); ``distortion``: the lens's
    OpenCV coefficients (the engine undistorts every frame first); ``fine_flow``: the engine with
    :func:`savo.infer.engine.odometry.fine_flow_settings` (``savo adapt``'s default), its flows
    down to the finest level.
    """
    from savo.infer.engine.odometry import Odometry, fine_flow_settings
    from savo.infer.stream.sources import open_source

    out_path = Path(out_path)
    identity = targets_identity(input_path, checkpoint, K, camera_height, fps, fine_flow)
    if distortion is not None:
        identity["distortion"] = np.round(np.asarray(distortion, dtype=np.float64), 8).tolist()
    if out_path.is_file():
        try:
            cached = GeometricTargets(out_path)
            if cached.meta.get("identity") == identity:
                log.info("geometric targets: reusing %s (%d confident steps of %d frames)", out_path, cached.confident_steps, len(cached))
                return cached, cached.meta["record"] | {"cached": True}
        except Exception as e:  # an unreadable cache is computed again
            log.warning("geometric targets: %s is not usable (%s); computing them again", out_path, e)
    t0 = time.perf_counter()
    source = open_source(input_path, fps=fps)
    engine = Odometry.from_checkpoint(checkpoint, device=device, K=K, distortion=distortion, camera_height=camera_height,
                                      pose="geometric", **(fine_flow_settings() if fine_flow else {}))
    poses, weights, logs, sigmas, sources = [], [], [], [], Counter()
    native_hw = None
    try:
        for frame in source:
            r = engine.process(frame.image)
            native_hw = frame.image.shape[:2]
            poses.append(r.pose)
            confident = r.pose_source == "geometric" and r.relative is not None and np.all(np.isfinite(r.relative))
            weights.append(min(1.0, r.inliers / INLIER_REF) if confident else 0.0)
            sources[r.pose_source.split(":")[0]] += 1
            m = engine.depth_measurements
            if m is None:
                logs.append(None)
                sigmas.append(None)
            else:
                d, sd = m
                bad = ~(np.isfinite(d) & (d > 0) & np.isfinite(sd) & (sd > 0))
                logs.append(np.where(bad, np.nan, np.log(np.where(bad, 1.0, d))).astype(np.float16))
                sigmas.append(np.where(bad, np.inf, sd).astype(np.float16))
        factor = engine.metric_factor if camera_height is not None else None
    finally:
        engine.close()
    if not poses:
        raise RuntimeError(f"compute_targets: {input_path} delivered no frames")
    shape = next((x.shape for x in logs if x is not None), (1, 1))
    log_depth = np.stack([np.full(shape, np.nan, np.float16) if x is None else x for x in logs])
    depth_sigma = np.stack([np.full(shape, np.inf, np.float16) if x is None else x for x in sigmas])
    pose_weight = np.asarray(weights, np.float32)
    record = {
        "frames": len(poses),
        "confident_steps": int((pose_weight > 0).sum()),
        "mean_step_weight": round(float(pose_weight[pose_weight > 0].mean()) if (pose_weight > 0).any() else 0.0, 3),
        "frames_with_depth": int(sum(x is not None for x in logs)),
        "depth_pixel_share": round(float(np.isfinite(log_depth.astype(np.float32)).mean()), 3),
        "pose_sources": dict(sources),
        "units": "metres (camera height)" if camera_height is not None else "the trajectory's (model units)",
        "metres_per_model_unit": None if factor is None else round(float(factor), 4),
        "flow": identity["flow"],
        "seconds": round(time.perf_counter() - t0, 1),
    }
    save_targets(out_path, np.stack(poses), pose_weight, log_depth, depth_sigma, native_hw,
                 {"identity": identity, "record": record})
    log.info("geometric targets: %d frames, %d confident steps, depth on %.0f %% of the pixels (%.0f s) -> %s",
             record["frames"], record["confident_steps"], 100 * record["depth_pixel_share"], record["seconds"], out_path)
    return GeometricTargets(out_path), record
