"""Output files of ``savo infer`` (all written atomically).

Layout of the output folder::

    depth/000000.png           16-bit KITTI depth PNG: round(depth * 256), 0 = none, at the
                               input's native size (H0, W0)
    depth_npy/000000.npy       (with --save-npy) float32 (H0, W0) depth
    depth_color/000000.png     (unless --no-colormap) magma colour map of the disparity
    trajectory_kitti.txt       N lines of 12 numbers: row-major 3x4 camera-to-world
    trajectory_tum.txt         "timestamp tx ty tz qx qy qz qw", timestamp = index / fps
    trajectory_top.png         top view (x right, z forward) of the camera path
    calib.txt                  (when intrinsics were given) "P2:" 3x4 K [I|0] at the native size
                               (the depth maps'; summary.json also gives it at the network size)
    summary.json               frames, fps, ms/frame by stage, path length, checkpoint, config,
                               how the run ended (stopped, input_end), frames skipped
    frames.jsonl               one JSON line per frame done (source, pose_source, inliers, ms,
                               pose) and per input frame skipped (savo.infer.stream.records)
    stream.json                the run's settings, checked by --resume
    depth_spill.f32            (--camera-height, while the input is not done) model-unit depth
                               maps waiting for the scale, kept for --resume

Depth and translations are in the model's (monocular, up-to-scale) units times the
user's ``--scale``; with the geometric pose and the intrinsics each depth map is fused with
the geometry and scaled to its own frame's triangulated points, so it is in the
trajectory's units frame by frame (metres with ``--camera-height``; summary.json's
``depth`` says which, and how much of each map the geometry covered). Frame files are numbered by output position (0, 1, ...: the frames
processed; skipped input frames leave no gap), not by the source names; ``frames.jsonl``
gives each one's source and ``summary.json`` lists the first 1000 sources.

The depth maps, ``frames.jsonl`` and both trajectories are written as the frames finish
(:mod:`savo.infer.stream.run_files`); with ``--camera-height`` the depth maps and trajectories
are written in metres once the scale is known (at the end, or when the run is stopped),
the trajectories holding the model-unit poses until then; the fused maps are metres as they
are written (a map before the stream's first triangulated frame is written again with that
frame's scale).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from savo.eval.kitti_odometry_metrics import trajectory_distances
from savo.eval.plots import colorize_depth, plot_trajectory
from savo.io.kitti import write_depth_png
from savo.io.poses import write_kitti_poses, write_tum
from savo.utils.atomic import atomic_open, atomic_save_image, atomic_write_json, atomic_write_text

__all__ = [
    "frame_stem",
    "write_depth_frame",
    "load_colormap",
    "write_trajectory_files",
    "write_calib",
    "plot_top_view",
    "path_length",
    "write_summary",
]


def frame_stem(index: int) -> str:
    return f"{index:06d}"


def write_depth_frame(
    out_dir: str | Path, index: int, depth: np.ndarray, *, save_npy: bool = False, colormap: bool = True
) -> None:
    """Write frame ``index``'s depth (h, w) as PNG (+ npy, + colour map) under ``out_dir``.

    Each file is written whole and renamed into place, so a killed run never leaves a torn
    map; they are not flushed to the disk one by one (an fsync per native-size map cost
    about as much as encoding it): the frame's record in ``frames.jsonl``, fsynced every
    100 lines, is what ``--resume`` goes by."""
    out_dir = Path(out_dir)
    stem = frame_stem(index)
    write_depth_png(out_dir / "depth" / f"{stem}.png", depth, fsync=False)
    if save_npy:
        with atomic_open(out_dir / "depth_npy" / f"{stem}.npy", "wb", fsync=False) as f:
            np.save(f, np.asarray(depth, dtype=np.float32))
    if colormap:
        atomic_save_image(out_dir / "depth_color" / f"{stem}.png", colorize_depth(np.asarray(depth)), fsync=False)


def load_colormap() -> None:
    """Import the colour-map code (matplotlib) now: with ``--camera-height`` the colour maps
    are only drawn at the end, and the import (tens of MB) then lands outside the stream's
    first frames, where its memory belongs."""
    colorize_depth(np.ones((2, 2), dtype=np.float32))


def write_trajectory_files(out_dir: str | Path, poses: np.ndarray, fps: float) -> dict[str, Path]:
    """``trajectory_kitti.txt`` and ``trajectory_tum.txt`` (timestamps index / fps)."""
    out_dir = Path(out_dir)
    poses = np.asarray(poses, dtype=np.float64)
    paths = {"kitti": out_dir / "trajectory_kitti.txt", "tum": out_dir / "trajectory_tum.txt"}
    write_kitti_poses(paths["kitti"], poses)
    write_tum(paths["tum"], poses, np.arange(len(poses), dtype=np.float64) / float(fps))
    return paths


def write_calib(path: str | Path, K: np.ndarray) -> None:
    """A KITTI-style calib file with one line ``P2: fx 0 cx 0 0 fy cy 0 0 0 1 0``.

    ``savo.io.kitti.intrinsics_from_calib(path)`` (camera ``image_2``, savo's default)
    reads K back.
    """
    P = np.zeros((3, 4))
    P[:, :3] = np.asarray(K, dtype=np.float64)
    atomic_write_text(path, "P2: " + " ".join(f"{v:.12e}" for v in P.reshape(-1)) + "\n")


def path_length(poses: np.ndarray) -> float:
    """Sum of the distances between consecutive camera positions."""
    return float(trajectory_distances(poses)[-1]) if len(poses) else 0.0


def plot_top_view(path: str | Path, poses: np.ndarray, title: str | None = None, units: str = "model units",
                  refined: np.ndarray | None = None):
    """Top view (x right, z forward) of a trajectory without ground truth, atomically; its
    axes in ``units`` (:func:`savo.infer.stream.summary.trajectory_units`); ``refined``
    (M, 4, 4): the refined trajectory drawn beside it. Returns the figure."""
    xyz = np.asarray(poses, dtype=np.float64)[:, :3, 3]
    if refined is None or len(refined) == 0:
        return plot_trajectory(None, xyz, path, labels=("Prediction",), title=title, units=units)
    ref = np.asarray(refined, dtype=np.float64)[:, :3, 3]
    return plot_trajectory(None, [xyz, ref], path, labels=("Online", "Refined"), title=title, units=units)


def write_summary(path: str | Path, summary: dict[str, Any]) -> None:
    atomic_write_json(path, summary)
