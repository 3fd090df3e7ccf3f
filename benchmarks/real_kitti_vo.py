"""Odometry on the real KITTI frames of ``../shared/data``: savo's pose sources beside zero
motion and a classical monocular pipeline, all evaluated by the same code.

Rows, per sequence:

- **zero motion**: every pose the identity;
- **classical (ORB + 5-point)**: the pipeline a user would pick instead of a learned model,
  at full resolution: OpenCV ORB (3000 features a frame), brute-force Hamming matching with
  cross-check, the 5-point essential matrix with RANSAC (``cv2.findEssentialMat``, 1 px,
  confidence 0.999) and ``cv2.recoverPose``, frame to frame; a pair whose median feature
  displacement is below 1 px is a stop (identity), and a pair whose rotation exceeds
  :data:`MAX_ROTATION_DEG` is a failed decomposition that repeats the previous step (the
  sanity check of any such pipeline: one such pair on seq 07 is a 180 deg flip). Its steps
  have unit length;
- **savo, --pose network**: ``savo infer`` with the shipped weights and the paper's
  PoseMaskNet pose;
- **savo (default)**: ``savo infer`` with the shipped weights and its defaults (the
  geometric pose: :mod:`savo.infer.engine.geometric_pose`);
- **savo, --camera-height 1.65**: the default pose in metres (KITTI's camera height).

savo runs through :func:`savo.infer.stream.run.infer_to_folder`, the code of ``savo infer``,
with the sequence's ``calib.txt``; its outputs go to ``--out`` (a temporary folder by
default). The ground truth is read only to evaluate.

Metrics:

- **snippet** ATE (m) / RE (deg): 5-frame snippets, least-squares scale per snippet (the
  paper's Table 2 protocol, :mod:`savo.eval.snippet`);
- **whole drive**: ATE (m) of all frames after Sim(3) Umeyama alignment
  (:func:`savo.eval.pose_metrics.absolute_trajectory_error`; with evo installed, evo's APE
  with Sim(3) alignment beside it as a cross-check); KITTI t_err (%) / r_err (deg/100 m)
  over 10-50 m segments (the drives are 60 and 91 m, too short for the devkit's 100-800 m;
  scale-aligned), from :func:`savo.eval.kitti_odometry_metrics.kitti_odometry_errors`;
- **path** (%): the path length's error against the ground truth's, for metric rows only.

Usage::

    python benchmarks/real_kitti_vo.py                       # every row, seq 06 and 07
    python benchmarks/real_kitti_vo.py --pred 07=out07/trajectory_kitti.txt   # and a trajectory of yours
    python benchmarks/real_kitti_vo.py --json results/real_vo.json --out runs/
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from savo.eval.kitti_odometry_metrics import kitti_odometry_errors, trajectory_distances
from savo.eval.motion_diagnostics import motion_diagnostics
from savo.eval.pose_metrics import absolute_trajectory_error, evaluate_pose
from savo.geometry.two_view import rotation_angle_deg
from savo.io.kitti import intrinsics_from_calib
from savo.io.poses import Trajectory, read_trajectory

REPO = Path(__file__).resolve().parents[1]
#: Below this median feature displacement (pixels) the camera is taken as standing still: the
#: essential matrix of a pair without parallax is degenerate (its rotation is noise).
MIN_PARALLAX_PX = 1.0
#: A frame-to-frame rotation above this (degrees) is a failed decomposition, not a 10 Hz motion.
MAX_ROTATION_DEG = 20.0
#: Segment lengths (m) of the whole-drive t_err / r_err: the longest that fit these drives.
SEGMENTS = (10, 20, 30, 40, 50)


def data_root() -> Path:
    return Path(os.environ.get("SAVO_DATA", REPO.parent / "shared" / "data")) / "kitti_odometry"


def classical_vo(images: list[Path], K: np.ndarray) -> tuple[np.ndarray, float]:
    """((N, 4, 4) camera-to-world poses from ORB + 5-point essential matrix, median ms a frame)."""
    orb = cv2.ORB_create(nfeatures=3000)
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    poses = [np.eye(4)]
    last = np.eye(4)
    prev = cv2.imread(str(images[0]), cv2.IMREAD_GRAYSCALE)
    kp_prev, des_prev = orb.detectAndCompute(prev, None)
    ms = []
    for path in images[1:]:
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        t0 = time.perf_counter()
        kp, des = orb.detectAndCompute(img, None)
        rel = np.eye(4)
        if des is not None and des_prev is not None:
            matches = matcher.match(des_prev, des)
            if len(matches) >= 8:
                p1 = np.float64([kp_prev[m.queryIdx].pt for m in matches])
                p2 = np.float64([kp[m.trainIdx].pt for m in matches])
            if len(matches) >= 8 and np.median(np.linalg.norm(p2 - p1, axis=1)) >= MIN_PARALLAX_PX:
                E, inliers = cv2.findEssentialMat(p1, p2, K, cv2.RANSAC, 0.999, 1.0)
                if E is not None and E.shape == (3, 3):
                    _, R, t, _ = cv2.recoverPose(E, p1, p2, K, mask=inliers)
                    # recoverPose: x_new = R x_prev + t, i.e. T_new_prev; savo chains T_prev_new.
                    T_new_prev = np.eye(4)
                    T_new_prev[:3, :3], T_new_prev[:3, 3] = R, t[:, 0]
                    rel = np.linalg.inv(T_new_prev)
                    rel = last if rotation_angle_deg(R) > MAX_ROTATION_DEG else rel
        last = rel
        ms.append(1000.0 * (time.perf_counter() - t0))
        poses.append(poses[-1] @ rel)
        kp_prev, des_prev = kp, des
    return np.stack(poses), float(np.median(ms))


def evo_ape(gt: np.ndarray, pred: np.ndarray) -> float | None:
    """evo's APE RMSE (translation, Sim(3) alignment), None without evo."""
    try:
        from evo.core import metrics
        from evo.core.trajectory import PoseTrajectory3D
    except ImportError:
        return None
    stamps = np.arange(len(pred), dtype=np.float64)
    ref = PoseTrajectory3D(poses_se3=list(gt[: len(pred)]), timestamps=stamps)
    est = PoseTrajectory3D(poses_se3=list(pred), timestamps=stamps)
    est.align(ref, correct_scale=True)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return float(ape.get_statistic(metrics.StatisticsType.rmse))


def evaluate(gt: np.ndarray, pred: np.ndarray, metric: bool) -> dict:
    """Every metric of one trajectory against the ground truth (matched by frame index)."""
    gt = gt[: len(pred)]
    idx = np.arange(len(pred), dtype=np.int64)
    snippet = evaluate_pose(Trajectory(gt, idx), Trajectory(pred, idx), "snippet")
    moving = np.ptp(pred[:, :3, 3], axis=0).max() > 1e-9
    # zero motion has no scale to fit: its segment errors are those of standing still
    kitti = kitti_odometry_errors(gt, idx, pred, idx, align="scale" if moving else "none", segment_lengths=SEGMENTS)
    gt_length, length = trajectory_distances(gt)[-1], trajectory_distances(pred)[-1]
    return {
        "snippet": snippet,
        "ate_sim3": absolute_trajectory_error(gt[:, :3, 3], pred[:, :3, 3], "7dof") if moving else None,
        "evo_ape_sim3": evo_ape(gt, pred) if moving else None,
        "t_err": kitti["t_err"],
        "r_err": kitti["r_err"],
        "path_error": (length / gt_length - 1.0) if metric else None,
        "motion": motion_diagnostics(gt, pred),
    }


def run_savo(images_dir: Path, calib: Path, out: Path, **options) -> tuple[np.ndarray, dict]:
    """(trajectory, summary.json) of ``savo infer`` over a sequence, with the shipped weights."""
    from savo.infer.stream.options import InferOptions
    from savo.infer.stream.run import infer_to_folder

    summary = infer_to_folder(
        InferOptions(checkpoint=None, input=images_dir, out=out, calib=calib, colormap=False, plot=False,
                     progress=False, **options)
    )
    return read_trajectory(out / "trajectory_kitti.txt").poses, summary


def _fmt(v, spec: str) -> str:
    width = "".join(c for c in spec.split(".")[0] if c.isdigit())
    return format("-", f">{width}") if v is None else format(v, spec)


def print_table(seq: str, frames: int, rows: dict) -> None:
    print(f"\nseq {seq}, {frames} frames: snippet = 5 frames, LS scale; drive = all frames, Sim(3); "
          f"t/r_err over {SEGMENTS[0]}-{SEGMENTS[-1]} m segments")
    print(f"  {'method':<36} {'snip ATE':>9} {'snip RE°':>9} {'drive ATE':>10} {'evo APE':>8} "
          f"{'t_err %':>8} {'r_err °/100m':>12} {'path %':>7} {'ms/frame':>9}")
    for name, r in rows.items():
        s = r["snippet"]
        path = None if r["path_error"] is None else 100.0 * r["path_error"]
        print(f"  {name:<36} {s['ate_mean']:>9.4f} {math.degrees(s['re_mean']):>9.3f} {_fmt(r['ate_sim3'], '>10.3f')} "
              f"{_fmt(r['evo_ape_sim3'], '>8.3f')} {_fmt(r['t_err'], '>8.2f')} {_fmt(r['r_err'], '>12.2f')} "
              f"{_fmt(path, '>+7.1f')} {_fmt(r.get('ms'), '>9.1f')}")
        if "pose_sources" in r:
            print(f"  {'':<36} pose sources {r['pose_sources']}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sequences", nargs="+", default=["06", "07"])
    p.add_argument("--camera", default="image_0")
    p.add_argument("--pred", action="append", default=[], metavar="SEQ=FILE",
                   help="a trajectory (trajectory_kitti.txt of savo infer / adapt) to evaluate beside the others")
    p.add_argument("--no-savo", action="store_true", help="leave out the savo rows (zero motion and classical only)")
    p.add_argument("--out", type=Path, help="keep savo infer's outputs under OUT/SEQ_ROW (default: a temporary folder)")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    root = data_root()
    if not root.is_dir():
        print(f"no KITTI odometry samples at {root} (set SAVO_DATA)", file=sys.stderr)
        return 2
    preds: dict[str, list[tuple[str, Path]]] = {}
    for item in args.pred:
        seq, _, path = item.partition("=")
        if not path or not Path(path).is_file():
            print(f"--pred {item}: {'give SEQ=FILE' if not path else 'no such trajectory file'}", file=sys.stderr)
            return 2
        preds.setdefault(seq, []).append((Path(path).parent.name or "savo", Path(path)))
    savo_rows = {
        "savo, --pose network": dict(pose="network"),
        "savo (default: geometric pose)": dict(),
        "savo, --camera-height 1.65": dict(camera_height=1.65),
    }
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        out_root = args.out or Path(tmp)
        for seq in args.sequences:
            seq_dir = root / "sequences" / seq
            images = sorted((seq_dir / args.camera).glob("*.png"))
            K = np.asarray(intrinsics_from_calib(seq_dir / "calib.txt", args.camera), dtype=np.float64)
            gt = read_trajectory(root / "poses" / f"{seq}.txt").poses
            gt = np.linalg.inv(gt[0]) @ gt[: len(images)]
            rows = {"zero motion": evaluate(gt, np.tile(np.eye(4), (len(images), 1, 1)), False)}
            classical, ms = classical_vo(images, K)
            rows["classical (ORB 3000 + 5-point, 1 px)"] = {**evaluate(gt, classical, False), "ms": ms}
            for name, options in ({} if args.no_savo else savo_rows).items():
                tag = name.split(",")[-1].strip(" ()").replace(" ", "_").replace(":", "").replace("-", "")
                traj, summary = run_savo(seq_dir / args.camera, seq_dir / "calib.txt", out_root / f"{seq}_{tag}", **options)
                rows[name] = {
                    **evaluate(gt, traj, "camera_height" in options),
                    "ms": summary["ms_per_frame"]["total"],
                    "pose_sources": summary["pose"]["sources"],
                }
                refined = out_root / f"{seq}_{tag}" / "trajectory_refined_kitti.txt"
                if options.get("pose") != "network" and refined.is_file():  # the keyframe-refined file of the run
                    rows[f"{name}, refined"] = evaluate(gt, read_trajectory(refined).poses, "camera_height" in options)
            for name, path in preds.get(seq, []):
                rows[f"{name} (--pred)"] = evaluate(gt, read_trajectory(path).poses[: len(images)], False)
            results[seq] = {"frames": len(images), "rows": rows}
            print_table(seq, len(images), rows)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
