"""``savo export-gt-depth``: project KITTI raw velodyne scans into the Eigen-split ground truth.

Writes the community's ``gt_depths.npz`` (key ``data``, one (H, W) float32 map per test
frame in list order) atomically; see :mod:`savo.eval.velodyne` for the protocol.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--kitti-raw", required=True, type=Path, metavar="DIR",
                        help="KITTI raw root (DIR/DATE/calib_*.txt, DIR/DATE/DRIVE/velodyne_points/data)")
    parser.add_argument("--split", default="eigen", choices=["eigen"], help="test split (default: eigen, 697 frames)")
    parser.add_argument("--split-file", type=Path, metavar="FILE",
                        help="a test-file list to use instead of the named split's")
    parser.add_argument("--out", type=Path, default=Path("gt_depths.npz"), metavar="FILE",
                        help="output .npz (default: gt_depths.npz)")
    parser.add_argument("--vel-depth", action="store_true",
                        help="store the velodyne forward distance x instead of the camera depth z")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from savo.eval.velodyne import export_gt_depths, read_eigen_test_files, save_gt_depths, split_file

    frames = read_eigen_test_files(args.split_file or split_file(args.split))

    def progress(it):
        return tqdm(it, total=len(frames), desc="projecting scans", unit="scan", file=sys.stderr)

    depths = export_gt_depths(args.kitti_raw, frames, vel_depth=args.vel_depth,
                              progress=None if args.no_progress or args.quiet else progress)
    save_gt_depths(args.out, depths)
    points = sum(int((d > 0).sum()) for d in depths)
    print(f"wrote {len(depths)} depth maps ({points / len(depths):.0f} points per map on average) to {args.out}")
    return 0
