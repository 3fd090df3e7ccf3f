"""Optical-flow accuracy: savo's flow methods against the exact flow of the synthetic world.

The exact flow of a frame pair (i, i+1) follows from frame i's ground-truth depth and the
two ground-truth poses: each pixel of frame i is back-projected, moved into camera i+1 and
projected (:mod:`savo.geometry` conventions). Pixels without a surface (sky), behind the
second camera or landing outside its image are left out; occlusions are not, so a few
pixels that frame i+1 does not see count against every method alike.

Reports, per method (``farneback`` and ``dis`` as ``data.flow_method`` computes them, and
``dis-finest0``: DIS's medium preset refined down to the full resolution, which savo does not
offer; the medium preset stops at half of it): the
mean, median and 90th-percentile end-point error in pixels, the mean on the pixels that move
more than 5 px (the near surfaces), the median ratio of the estimated to the exact flow's
length there (below 1: the method falls short of the large motions), and the median time
per pair on one OpenCV thread.

The world: ``--world DIR`` (a folder written by ``savo synth`` or a demo's ``DIR/data/synth-*``),
else the demo's seed-0 world rendered into ``--cache`` (about a minute on 2 cores).

Usage::

    python benchmarks/flow_accuracy.py                         # seed-0 demo world, 64x192
    python benchmarks/flow_accuracy.py --world demo_out/data/synth-faa639312f56 --sequences 05 06
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from savo.data.flow import dense_flow, flow_params_for, to_grey
from savo.geometry.warp import reproject
from savo.io.kitti import intrinsics_from_calib, read_depth_png, read_image
from savo.io.poses import read_kitti_poses

METHODS = ("farneback", "dis", "dis-finest0")
BIG_MOTION_PX = 5.0


def exact_flow(depth: np.ndarray, K: np.ndarray, T_next_this: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 2) exact flow of frame i's pixels into frame i+1, and the (H, W) mask of where it is defined."""
    h, w = depth.shape
    d = torch.from_numpy(depth.astype(np.float64))[None, None]
    Kt = torch.from_numpy(K.astype(np.float64))[None]
    T = torch.from_numpy(T_next_this.astype(np.float64))[None]
    pix, z2 = reproject(d, T, Kt)  # frame i's pixels and their depth in camera i+1
    uv = pix[0].permute(2, 0, 1).numpy()  # (2, H, W)
    z2 = z2[0, 0].numpy()
    ys, xs = np.mgrid[0:h, 0:w]
    flow = np.stack([uv[0] - xs, uv[1] - ys], -1)
    valid = (depth > 0) & (z2 > 0.1) & (uv[0] >= 0) & (uv[0] <= w - 1) & (uv[1] >= 0) & (uv[1] <= h - 1)
    return flow, valid


def _flow(method: str, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if method == "dis-finest0":
        dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
        dis.setFinestScale(0)
        return dis.calc(a, b, None)
    return dense_flow(a, b, flow_params_for(method))


def _demo_world(cache: Path) -> Path:
    from savo.demo.pipeline import DemoOptions, ensure_demo_world

    return ensure_demo_world(DemoOptions(out=str(cache / "out"), data_dir=str(cache), minutes=10, progress=False))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--world", type=Path, help="a rendered synthetic world (default: the demo's seed-0 world)")
    ap.add_argument("--cache", type=Path, default=Path.home() / ".cache" / "savo" / "bench_flow_accuracy")
    ap.add_argument("--sequences", nargs="+", default=["05", "06"], help="sequences to measure (default: the demo's test ones)")
    ap.add_argument("--frames", type=int, default=120, help="use pairs among the first N frames (default 120)")
    ap.add_argument("--every", type=int, default=6, help="every k-th pair (default 6)")
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    root = args.world or _demo_world(args.cache)
    errors: dict[str, dict[str, list]] = {m: {"all": [], "big": [], "ratio": [], "ms": []} for m in args.methods}
    size = None
    for seq in args.sequences:
        folder = root / "sequences" / seq
        K = intrinsics_from_calib(folder / "calib.txt")
        poses = read_kitti_poses(root / "poses" / f"{seq}.txt")
        images = sorted((folder / "image_2").glob("*.png"))
        last = min(args.frames, len(images)) - 1
        for i in range(0, last, args.every):
            depth = read_depth_png(folder / "depth" / images[i].name)
            flow, valid = exact_flow(depth, K, np.linalg.inv(poses[i + 1]) @ poses[i])
            length = np.linalg.norm(flow, axis=-1)
            big = valid & (length > BIG_MOTION_PX)
            a, b = to_grey(read_image(images[i])), to_grey(read_image(images[i + 1]))
            size = a.shape
            for m in args.methods:
                t = time.perf_counter()
                est = _flow(m, a, b)
                errors[m]["ms"].append(1000.0 * (time.perf_counter() - t))
                epe = np.linalg.norm(est - flow, axis=-1)
                errors[m]["all"].append(epe[valid])
                errors[m]["big"].append(epe[big])
                errors[m]["ratio"].append(np.linalg.norm(est[big], axis=-1) / length[big])
    results = {}
    print(f"world {root}, sequences {' '.join(args.sequences)}, {size[0]}x{size[1]}, every {args.every}th pair of the first {args.frames}")
    print(f"{'method':10s} {'EPE mean':>9s} {'median':>7s} {'p90':>6s} {'>5px mean':>10s} {'>5px length':>12s} {'share >5px':>11s} {'ms/pair':>8s}")
    for m, e in errors.items():
        all_, big = np.concatenate(e["all"]), np.concatenate(e["big"])
        results[m] = {
            "epe_mean": float(all_.mean()),
            "epe_median": float(np.median(all_)),
            "epe_p90": float(np.percentile(all_, 90)),
            "epe_big_mean": float(big.mean()),
            "length_ratio_big": float(np.median(np.concatenate(e["ratio"]))),
            "big_share": float(big.size / all_.size),
            "ms_per_pair": float(np.median(e["ms"])),
        }
        r = results[m]
        print(f"{m:10s} {r['epe_mean']:9.2f} {r['epe_median']:7.2f} {r['epe_p90']:6.2f} {r['epe_big_mean']:10.2f} "
              f"{r['length_ratio_big']:11.2f}x {100 * r['big_share']:10.0f}% {r['ms_per_pair']:8.1f}")
    if args.json:
        args.json.write_text(json.dumps({"world": str(root), "sequences": args.sequences, "results": results}, indent=1))


if __name__ == "__main__":
    main()
