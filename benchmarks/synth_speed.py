"""Speed of the synthetic-world renderer on one core, and how well its GT explains the motion.

    .venv/bin/python benchmarks/synth_speed.py            # 128x416, 2 sequences x 100 frames
    .venv/bin/python benchmarks/synth_speed.py --write    # also time `render_world` (PNG writing included)
    .venv/bin/python benchmarks/synth_speed.py --warp     # also the photometric warp ratio

Prints frames/s of rendering (wall clock and CPU time of this process, which is less
sensitive to other jobs on a shared machine), the per-sequence set-up time (scene,
textures), and with --warp the ratio of unwarped to warped photometric error of
consecutive frames (frame t+1 warped onto frame t with GT depth and pose; pairs where the
car moves at least 0.3 m, as the ratio falls towards 1 as the motion goes to 0). Threads are
limited to one (numpy/BLAS/OpenCV) so the figure is per core.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from savo.synth import make_sequence, render_world, synth_intrinsics  # noqa: E402
from savo.synth.render import Renderer  # noqa: E402

MIN_MOTION = 0.3  # metres between the frames of a pair used for the warp ratio


def _warp_ratios(seq, renderer, height, width, pairs):
    import torch

    from savo.geometry import inverse_warp

    torch.set_num_threads(1)
    K = torch.tensor(synth_intrinsics(height, width))[None]
    poses = seq.poses
    ratios = []
    for t in pairs:
        rgb_t, depth_t = renderer.render(seq.path.poses[t])
        rgb_s, _ = renderer.render(seq.path.poses[t + 1])
        if np.linalg.norm(poses[t + 1, :3, 3] - poses[t, :3, 3]) < MIN_MOTION:
            continue  # (nearly) standing still: the unwarped error is tiny too
        tgt = torch.tensor(rgb_t).permute(2, 0, 1)[None].double() / 255
        src = torch.tensor(rgb_s).permute(2, 0, 1)[None].double() / 255
        depth = torch.tensor(np.round(depth_t * 256.0) / 256.0).double()[None, None]  # as stored in the PNG
        T = torch.tensor(np.linalg.inv(poses[t + 1]) @ poses[t])[None]
        warped, valid = inverse_warp(src, depth, T, K)
        m = valid[0, 0] > 0
        ratios.append(((src - tgt).abs().mean(1)[0][m].mean() / (warped - tgt).abs().mean(1)[0][m].mean()).item())
    return ratios


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--height", type=int, default=128)
    parser.add_argument("--width", type=int, default=416)
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--sequences", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--write", action="store_true", help="also time render_world, PNG writing included")
    parser.add_argument("--warp", action="store_true", help="also measure the GT warp ratio")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    H, W = args.height, args.width
    K = synth_intrinsics(H, W)
    setup = wall = cpu = 0.0
    ratios: list[float] = []
    for index in range(args.sequences):
        t0 = time.perf_counter()
        seq = make_sequence(args.seed, index, args.frames)
        renderer = Renderer(seq.scene, K, H, W)
        setup += time.perf_counter() - t0
        w0, c0 = time.perf_counter(), time.process_time()
        for i in range(args.frames):
            renderer.render(seq.path.poses[i])
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
        if args.warp:
            ratios += _warp_ratios(seq, renderer, H, W, range(0, args.frames - 1, max(1, args.frames // 10)))
    n = args.sequences * args.frames
    print(f"synthetic world at {H}x{W}, {args.sequences} sequences x {args.frames} frames, one thread")
    print(f"  render: {n / wall:.1f} frames/s wall clock, {n / cpu:.1f} frames/s of CPU time")
    print(f"  set-up per sequence (scene + textures): {setup / args.sequences:.2f} s")
    if args.write:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            render_world(tmp, args.sequences, args.frames, H, W, seed=args.seed, progress=False)
            print(f"  render_world incl. PNG writing and set-up: {n / (time.perf_counter() - t0):.1f} frames/s")
    if args.warp:
        print(
            f"  GT warp, unwarped/warped photometric error over {len(ratios)} pairs moving >= {MIN_MOTION} m: "
            f"median {np.median(ratios):.2f}, min {np.min(ratios):.2f}"
        )


if __name__ == "__main__":
    main()
