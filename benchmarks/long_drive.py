"""Drift over a long drive: a real sequence played forth and back into one long video.

The longest real drive at hand is seq 07's 160 frames of ``../shared/data`` (91 m). Played
forth and back (frames 0..159, then 158..1, again and again; the ground truth follows the
same order, and the camera drives the same road backwards on every second half) it makes a
drive of any length on real images: four passes are 1272 frames and about 725 m. The video
is written as MJPEG at full size (what a dashcam hands over), decoded by ``savo infer``.

Rows:

- **savo** ``savo infer --calib calib.txt --camera-height 1.65`` over the video (metres):
  the online trajectory (``trajectory_kitti.txt``) and the keyframe-refined one written
  beside it (``trajectory_refined_kitti.txt``, :mod:`savo.infer.engine.refinement`), from
  the same run;
- **classical (ORB + 5-point), true step lengths**: ``benchmarks/real_kitti_vo.py``'s
  pipeline on the same frames (the PNGs in the same order), each step scaled to the ground
  truth's length (a monocular pipeline has no scale: this gives it the best one).

Metrics, with no alignment (both trajectories start at the ground truth's first pose and are
metric): KITTI devkit t_err (%) and r_err (deg/100 m) over 100-800 m segments
(:func:`savo.eval.kitti_odometry_metrics.kitti_odometry_errors`), ATE (m, positions, no
alignment), the path length's error, and at the end of each pass (the camera is back at
frame 1) the distance of the estimate from the ground truth.

Usage::

    python benchmarks/long_drive.py                        # seq 07, 4 passes
    python benchmarks/long_drive.py --passes 2 --images DIR --poses POSES.txt --calib calib.txt
    python benchmarks/long_drive.py --json results/long_drive.json --keep runs/long07
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from savo.eval.kitti_odometry_metrics import kitti_odometry_errors, trajectory_distances
from savo.io.kitti import intrinsics_from_calib
from savo.io.poses import read_trajectory

sys.path.insert(0, str(Path(__file__).resolve().parent))
from real_kitti_vo import classical_vo, data_root, run_savo  # noqa: E402
from real_video_speed import cpu_name  # noqa: E402

#: The devkit's segment lengths (m).
SEGMENTS = (100, 200, 300, 400, 500, 600, 700, 800)


def forth_and_back(n: int, passes: int) -> np.ndarray:
    """Frame order of ``passes`` forth-and-back passes over ``n`` frames: 0..n-1, n-2..1, ..."""
    one = np.concatenate([np.arange(n), np.arange(n - 2, 0, -1)])
    return np.tile(one, passes)


def write_video(images: list[Path], order: np.ndarray, path: Path, fps: float = 10.0) -> None:
    """The frames in ``order`` as an MJPEG video (colour, full size)."""
    first = cv2.imread(str(images[0]), cv2.IMREAD_COLOR)
    h, w = first.shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    if not writer.isOpened():
        raise RuntimeError(f"{path}: OpenCV cannot write MJPEG here")
    cache: dict[int, np.ndarray] = {}
    for i in order:
        if int(i) not in cache:
            cache[int(i)] = cv2.imread(str(images[int(i)]), cv2.IMREAD_COLOR)
        writer.write(cache[int(i)])
    writer.release()


def with_true_lengths(poses: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """``poses`` re-chained with each step's translation scaled to the ground truth's length
    (a step with no translation stays a stop)."""
    out = [gt[0].copy()]
    for i in range(1, len(poses)):
        rel = np.linalg.inv(poses[i - 1]) @ poses[i]
        gt_len = np.linalg.norm((np.linalg.inv(gt[i - 1]) @ gt[i])[:3, 3])
        n = np.linalg.norm(rel[:3, 3])
        if n > 1e-12:
            rel[:3, 3] *= gt_len / n
        out.append(out[-1] @ rel)
    return np.stack(out)


def drift_metrics(gt: np.ndarray, pred: np.ndarray, pass_len: int) -> dict:
    """t_err / r_err (100-800 m, no alignment), ATE (no alignment), path error, end-of-pass errors."""
    idx = np.arange(len(pred), dtype=np.int64)
    k = kitti_odometry_errors(gt, idx, pred, idx, align="none", segment_lengths=SEGMENTS)
    err = np.linalg.norm(pred[:, :3, 3] - gt[:, :3, 3], axis=1)
    ends = np.arange(pass_len - 1, len(pred), pass_len)
    return {
        "t_err": k["t_err"],
        "r_err": k["r_err"],
        "ate": float(np.sqrt(np.mean(err**2))),
        "path_error": float(trajectory_distances(pred)[-1] / trajectory_distances(gt)[-1] - 1.0),
        "end_of_pass_m": [float(err[e]) for e in ends],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--images", type=Path, help="image folder (default: seq 07 image_0 of ../shared/data)")
    p.add_argument("--poses", type=Path, help="KITTI poses of those images (default: poses/07.txt)")
    p.add_argument("--calib", type=Path, help="calib.txt of those images (default: seq 07's)")
    p.add_argument("--passes", type=int, default=4, help="forth-and-back passes (default 4: 1272 frames of 07)")
    p.add_argument("--camera-height", type=float, default=1.65)
    p.add_argument("--no-classical", action="store_true")
    p.add_argument("--keep", type=Path, help="keep the video and savo's outputs here")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    seq_dir = data_root() / "sequences" / "07"
    images_dir = args.images or seq_dir / "image_0"
    calib = args.calib or seq_dir / "calib.txt"
    poses_file = args.poses or data_root() / "poses" / "07.txt"
    for path in (images_dir, calib, poses_file):
        if not path.exists():
            print(f"{path}: not found (set SAVO_DATA or give --images/--poses/--calib)", file=sys.stderr)
            return 2
    images = sorted(images_dir.glob("*.png"))
    gt_all = read_trajectory(poses_file).poses[: len(images)]
    order = forth_and_back(len(images), args.passes)
    gt = np.linalg.inv(gt_all[0]) @ gt_all[order]
    pass_len = 2 * len(images) - 2
    print(f"{cpu_name()}\n{images_dir}: {len(images)} frames -> {len(order)} frames forth and back "
          f"({args.passes} passes), {trajectory_distances(gt)[-1]:.0f} m")
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        video = root / "forth_and_back.avi"
        write_video(images, order, video)
        traj, summary = run_savo(video, calib, root / "savo", camera_height=args.camera_height)
        ms = summary["ms_per_frame"]["total"]
        results["savo --camera-height"] = {**drift_metrics(gt, traj, pass_len), "ms": ms}
        refined = read_trajectory(root / "savo" / "trajectory_refined_kitti.txt").poses
        results["savo --camera-height, refined"] = {**drift_metrics(gt, refined, pass_len), "ms": ms}
        print(f"keyframe stretches: {(summary['pose'].get('refinement') or {}).get('stretches')}")
        if not args.no_classical:
            K = np.asarray(intrinsics_from_calib(calib, "image_0"), dtype=np.float64)
            classical, ms = classical_vo([images[int(i)] for i in order], K)
            results["classical, true step lengths"] = {**drift_metrics(gt, with_true_lengths(classical, gt), pass_len), "ms": ms}
    print(f"\n  {'method':<32} {'t_err %':>8} {'r_err °/100m':>13} {'ATE m':>7} {'path %':>7} {'ms/frame':>9}  error at each pass end (m)")
    for name, r in results.items():
        ends = " ".join(f"{e:.2f}" for e in r["end_of_pass_m"])
        print(f"  {name:<32} {r['t_err']:>8.2f} {r['r_err']:>13.2f} {r['ate']:>7.2f} {100 * r['path_error']:>+7.1f} "
              f"{r['ms']:>9.1f}  {ends}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"cpu": cpu_name(), "frames": len(order), "rows": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
