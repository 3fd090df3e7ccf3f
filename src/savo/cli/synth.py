"""``savo synth``: render the synthetic street world in the KITTI odometry layout."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder (created; reused when it holds the same world)")
    parser.add_argument("--sequences", type=int, default=6, help="number of sequences, named 00, 01, ... (default 6)")
    parser.add_argument("--frames", type=int, default=120, help="frames per sequence, 10 Hz (default 120)")
    parser.add_argument("--height", type=int, default=128, help="image height, even, >= 32 (default 128)")
    parser.add_argument("--width", type=int, default=416, help="image width, even, >= 32 (default 416)")
    parser.add_argument("--seed", type=int, default=0, help="random seed; the same seed gives identical files (default 0)")
    parser.add_argument("--workers", type=int, default=1, help="processes rendering sequences in parallel (default 1)")
    parser.add_argument("--overwrite", action="store_true", help="replace a synthetic world with other parameters in --out")


def run(args: argparse.Namespace) -> int:
    from savo.synth import render_world

    summary = render_world(
        args.out,
        sequences=args.sequences,
        frames=args.frames,
        height=args.height,
        width=args.width,
        seed=args.seed,
        workers=args.workers,
        overwrite=args.overwrite,
        progress=not args.quiet,
    )
    what = f"{len(summary.sequences)} sequences x {summary.frames} frames at {summary.height}x{summary.width} (seed {summary.seed})"
    if summary.reused:
        print(f"synthetic world already in {summary.root}: {what}; nothing rendered")
    else:
        fps = len(summary.sequences) * summary.frames / max(summary.seconds, 1e-9)
        print(f"rendered {what} into {summary.root} in {summary.seconds:.1f} s ({fps:.1f} frames/s)")
    print(f"  images: {summary.root}/sequences/NN/image_2, depth: .../depth, poses: {summary.root}/poses/NN.txt")
    return 0
