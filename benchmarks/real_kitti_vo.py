"""Odometry on the real KITTI frames of ``../shared/data``: savo beside zero motion and a
classical monocular pipeline, with one evaluation (savo's snippet protocol and motion
decomposition) for all of them.

The classical pipeline is what a user would pick instead of a learned model: OpenCV ORB
features (2000 a frame), brute-force Hamming matching with cross-check, the 5-point
essential matrix with RANSAC (``cv2.findEssentialMat``, threshold 1 px) and
``cv2.recoverPose``, frame to frame; a pair whose median feature displacement is below
1 px is a stop (identity). Its steps have unit length (monocular scale is
unknown), so within a 5-frame snippet the least-squares scale of the snippet protocol
fits a constant speed. The ground truth is read only to evaluate.

Usage::

    python benchmarks/real_kitti_vo.py                                   # zero motion + classical, seq 06 and 07
    python benchmarks/real_kitti_vo.py --pred 07=out07/trajectory_kitti.txt --pred 06=out06/trajectory_kitti.txt
    python benchmarks/real_kitti_vo.py --json results/real_vo.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

import cv2
import numpy as np

from savo.eval.motion_diagnostics import motion_diagnostics
from savo.eval.pose_metrics import evaluate_pose
from savo.io.kitti import intrinsics_from_calib
from savo.io.poses import Trajectory, read_trajectory

REPO = Path(__file__).resolve().parents[1]
#: Below this median feature displacement (pixels) the camera is taken as standing still: the
#: essential matrix of a pair without parallax is degenerate (its rotation is noise), which
#: is how every monocular pipeline treats a stop.
MIN_PARALLAX_PX = 1.0


def data_root() -> Path:
    return Path(os.environ.get("SAVO_DATA", REPO.parent / "shared" / "data")) / "kitti_odometry"


def classical_vo(images: list[Path], K: np.ndarray) -> np.ndarray:
    """(N, 4, 4) camera-to-world poses from ORB + 5-point essential matrix, frame to frame."""
    orb = cv2.ORB_create(nfeatures=2000)
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    poses = [np.eye(4)]
    prev = cv2.imread(str(images[0]), cv2.IMREAD_GRAYSCALE)
    kp_prev, des_prev = orb.detectAndCompute(prev, None)
    for path in images[1:]:
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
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
        poses.append(poses[-1] @ rel)
        kp_prev, des_prev = kp, des
    return np.stack(poses)


def evaluate(gt: np.ndarray, pred: np.ndarray) -> dict:
    idx = np.arange(len(pred), dtype=np.int64)
    snippet = evaluate_pose(Trajectory(gt[: len(pred)], idx), Trajectory(pred, idx), "snippet")
    return {"snippet": snippet, "motion": motion_diagnostics(gt[: len(pred)], pred)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sequences", nargs="+", default=["06", "07"])
    p.add_argument("--camera", default="image_0")
    p.add_argument("--pred", action="append", default=[], metavar="SEQ=FILE",
                   help="a savo trajectory (trajectory_kitti.txt of savo infer / adapt) to evaluate beside the others")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    root = data_root()
    if not root.is_dir():
        print(f"no KITTI odometry samples at {root} (set SAVO_DATA)", file=sys.stderr)
        return 2
    preds: dict[str, list[tuple[str, Path]]] = {}
    for item in args.pred:
        seq, _, path = item.partition("=")
        preds.setdefault(seq, []).append((Path(path).parent.name or "savo", Path(path)))
    results: dict[str, dict] = {}
    for seq in args.sequences:
        images = sorted((root / "sequences" / seq / args.camera).glob("*.png"))
        K = np.asarray(intrinsics_from_calib(root / "sequences" / seq / "calib.txt", args.camera), dtype=np.float64)
        gt = read_trajectory(root / "poses" / f"{seq}.txt").poses
        gt = np.linalg.inv(gt[0]) @ gt[: len(images)]
        rows = {"zero motion": evaluate(gt, np.tile(np.eye(4), (len(images), 1, 1))),
                "classical (ORB + 5-point)": evaluate(gt, classical_vo(images, K))}
        for name, path in preds.get(seq, []):
            traj = read_trajectory(path).poses
            rows[f"savo ({name})"] = evaluate(gt, traj[: len(images)])
        results[seq] = {"frames": len(images), "rows": rows}
        print(f"seq {seq}, {len(images)} frames ({args.camera}); snippet protocol, 5 frames")
        print(f"  {'method':<34} {'ATE (m)':>8} {'RE (deg)':>9} {'yaw gain':>9} {'dir err (deg)':>14}")
        for name, r in rows.items():
            s, m = r["snippet"], r["motion"]
            gain = "-" if m["yaw_gain"] is None else f"{m['yaw_gain']:.2f}"
            direction = "-" if m["direction_error_deg"] is None else f"{m['direction_error_deg']:.2f}"
            print(f"  {name:<34} {s['ate_mean']:>8.4f} {math.degrees(s['re_mean']):>9.3f} {gain:>9} {direction:>14}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
