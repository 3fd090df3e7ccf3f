"""Milliseconds per frame of the default ``savo infer`` path on KITTI-size frames, by stage,
beside the classical pipeline in the same run.

The default path: the shipped weights (:func:`savo.weights.default_checkpoint`), the
geometric pose (:mod:`savo.infer.engine.geometric_pose`: DIS flow at half resolution and the
essential matrix on a second thread beside the networks), the precision ``savo infer``
picks on this machine, BatchNorm folded. Frames: the real KITTI odometry images of
``../shared/data`` (seq 07, 1226x370 grey as RGB), decoded before the clock starts (a camera
hands over decoded frames). The default path includes the depth stage
(:mod:`savo.infer.engine.depth_stage`: the fused native-size depth, ``fusion``); a row
without it gives its cost in the same run. The classical pipeline is ``benchmarks/real_kitti_vo.py``'s
(ORB 3000 features at full resolution, 5-point RANSAC), timed on the same frames.

Usage::

    python benchmarks/real_video_speed.py                  # 80 frames after 5 warm-up frames
    python benchmarks/real_video_speed.py --frames 150 --camera-height 1.65
    python benchmarks/real_video_speed.py --json results/speed.json
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

from savo import weights
from savo.infer.engine.frame import STAGES
from savo.infer.engine.odometry import Odometry
from savo.infer.engine.threads import give_geometry_a_core
from savo.io.kitti import intrinsics_from_calib, read_image

sys.path.insert(0, str(Path(__file__).resolve().parent))
from real_kitti_vo import classical_vo, data_root  # noqa: E402


def cpu_name() -> str:
    """The CPU model and its vector extensions, for the record beside every timing."""
    model, flags = platform.processor() or platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
            elif line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
    except OSError:
        pass
    ext = [f for f in ("avx2", "fma", "avx512f", "avx512_bf16", "amx_tile") if f in flags]
    return f"{model} ({', '.join(ext) or 'no AVX2'}), {os.cpu_count()} CPUs"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sequence", default="07")
    p.add_argument("--frames", type=int, default=80, help="timed frames (after the warm-up)")
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--camera-height", type=float, help="time the metric path (the road's flow at full resolution) too")
    p.add_argument("--threads", type=int, help="torch intra-op threads (default: savo infer's, give_geometry_a_core)")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    with give_geometry_a_core():  # what savo infer does with the geometric pose on a CPU
        if args.threads:
            torch.set_num_threads(args.threads)
        return _run(args)


def _run(args) -> int:
    seq = data_root() / "sequences" / args.sequence
    files = sorted((seq / "image_0").glob("*.png"))[: args.frames + args.warmup]
    if not files:
        print(f"no KITTI frames at {seq} (set SAVO_DATA)", file=sys.stderr)
        return 2
    frames = [read_image(f) for f in files]
    K = np.asarray(intrinsics_from_calib(seq / "calib.txt", "image_0"), dtype=np.float64)
    rows = {}
    for name, kwargs in (("savo infer (default)", {}), ("default without depth fusion", {"fuse_depth": False}),
                         ("savo infer --pose network", {"pose": "network"}),
                         *((("savo infer --camera-height", {"camera_height": args.camera_height}),)
                           if args.camera_height else ())):
        engine = Odometry.from_checkpoint(weights.default_checkpoint(), K=K, **kwargs)
        t0 = time.perf_counter()
        for f in frames:
            engine.process(f)
        wall = time.perf_counter() - t0
        engine.close()
        rows[name] = {"ms": engine.median_timings(skip_first=args.warmup), "fps_wall": len(frames) / wall,
                      "precision": engine.precision}
    _, classical_ms = classical_vo(files, K)
    h, w = frames[0].shape[:2]
    print(f"KITTI {args.sequence}, {w}x{h}, {args.frames} frames after {args.warmup}; {cpu_name()}; "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(f"{'path':<28} " + " ".join(f"{c:>10}" for c in STAGES) + f" {'fps':>6}")
    for name, r in rows.items():
        print(f"{name:<28} " + " ".join(f"{r['ms'][c]:>10.2f}" for c in STAGES) + f" {1000.0 / r['ms']['total']:>6.1f}")
    print(f"{'classical (ORB + 5-point)':<28} {'':>10} " + f"{classical_ms:>10.2f} (median ms a frame, detection to pose)")
    print("(medians over frames: the stages need not add up to the total's median; geometry runs beside the networks)")
    if args.json:
        from savo.utils.atomic import atomic_write_json

        atomic_write_json(args.json, {"cpu": cpu_name(), "frames": args.frames, "rows": rows, "classical_ms": classical_ms})
    return 0


if __name__ == "__main__":
    sys.exit(main())
