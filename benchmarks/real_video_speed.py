"""Milliseconds per frame of ``savo infer``'s default path and of its metric path
(``--camera-height``) side by side, by stage, beside the classical pipeline, in one run.

The default path: the shipped weights (:func:`savo.weights.default_checkpoint`), the
geometric pose (:mod:`savo.infer.engine.geometric_pose`: DIS flow at 0.4 of the native size
and the essential matrix on a second thread beside the networks), the precision ``savo
infer`` picks on this machine, BatchNorm folded, the depth stage
(:mod:`savo.infer.engine.depth_stage`: the fused native-size depth, ``fusion``; a path
without it gives its cost in the same run), the keyframe refinement
(:mod:`savo.infer.engine.refinement`: its flow every third frame on the geometry thread
beside the depth stage, waited for at the end of the frame; a path without it gives its cost). The metric path adds the road's flow
(:mod:`savo.infer.engine.road_scale`, on whichever of the two threads is free first) and
its plane. ``--fine-flow`` takes the geometric stage's flows down to the finest level
(:func:`savo.infer.engine.odometry.fine_flow_settings`). ``--pose network`` is the paper's PoseMaskNet pose. Frames: the real KITTI odometry images
of ``../shared/data`` (seq 07, 1226x370 grey as RGB), decoded before the clock starts (a
camera hands over decoded frames). The engines take the frames in turn, one frame each
before the next frame (the same frames under the same load: the ratios are of one run
even where other jobs share the CPU), for ``--rounds`` rounds, each round a fresh set of
engines; the classical pipeline is ``benchmarks/real_kitti_vo.py``'s (ORB 3000 features at
full resolution, 5-point RANSAC), timed on the same frames after each round.

Printed: each path's stage medians over every round's timed frames, then per round the
median totals and the ratios metric / default and default / classical (their spread over
the rounds says how noisy the machine was), and the process's CPU time a frame of the
default and the metric path (both threads: what the metres cost where other jobs leave the
engine no idle core).

Usage::

    python benchmarks/real_video_speed.py                  # 3 rounds of 80 frames after 5 warm-up frames
    python benchmarks/real_video_speed.py --frames 150 --rounds 5 --camera-height 1.65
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
from savo.infer.engine.odometry import Odometry, fine_flow_settings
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
    p.add_argument("--rounds", type=int, default=3, help="rounds of every path over the frames (fresh engines each)")
    p.add_argument("--camera-height", type=float, default=1.65, help="the metric path's camera height (KITTI's: 1.65 m)")
    p.add_argument("--threads", type=int, help="torch intra-op threads (default: savo infer's, give_geometry_a_core)")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    with give_geometry_a_core():  # what savo infer does with the geometric pose on a CPU
        if args.threads:
            torch.set_num_threads(args.threads)
        return _run(args)


PATHS = {
    "default": {},
    "metric": None,  # --camera-height, filled in from the arguments
    "no fusion": {"fuse_depth": False},
    "no check": {"check_intrinsics": False},
    "no refinement": {"refine": False},
    "pose network": {"pose": "network"},
    "fine flow": fine_flow_settings(),
}
LABELS = {"default": "savo infer (default)", "metric": "savo infer --camera-height",
          "no fusion": "default without depth fusion", "no check": "default without the calib check",
          "no refinement": "default without refinement", "pose network": "savo infer --pose network",
          "fine flow": "savo infer --fine-flow"}


def _round(frames: list[np.ndarray], K: np.ndarray, paths: dict, warmup: int) -> dict:
    """One round: fresh engines of every path, each frame through each engine in turn."""
    engines = {name: Odometry.from_checkpoint(weights.default_checkpoint(), K=K, **kw) for name, kw in paths.items()}
    cpu = {name: [] for name in engines}
    for f in frames:
        for name, engine in engines.items():
            c0 = time.process_time()
            engine.process(f)
            cpu[name].append(1000.0 * (time.process_time() - c0))
    out = {}
    for name, engine in engines.items():
        engine.close()
        out[name] = {"ms": engine.median_timings(skip_first=warmup), "cpu_ms": float(np.median(cpu[name][warmup:])),
                     "timings": {k: list(v)[warmup:] for k, v in engine.timings.items()},
                     "precision": engine.precision}
    return out


def _run(args) -> int:
    seq = data_root() / "sequences" / args.sequence
    files = sorted((seq / "image_0").glob("*.png"))[: args.frames + args.warmup]
    if not files:
        print(f"no KITTI frames at {seq} (set SAVO_DATA)", file=sys.stderr)
        return 2
    frames = [read_image(f) for f in files]
    K = np.asarray(intrinsics_from_calib(seq / "calib.txt", "image_0"), dtype=np.float64)
    paths = {**PATHS, "metric": {"camera_height": args.camera_height}}
    rounds = []
    for _ in range(args.rounds):
        r = _round(frames, K, paths, args.warmup)
        _, r["classical_ms"] = classical_vo(files, K)
        rounds.append(r)
    h, w = frames[0].shape[:2]
    print(f"KITTI {args.sequence}, {w}x{h}, {args.frames} frames after {args.warmup}, {args.rounds} rounds; {cpu_name()}; "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads; load average {_load()}")
    print(f"{'path (stage medians, ms)':<28} " + " ".join(f"{c:>10}" for c in STAGES) + f" {'fps':>6} {'CPU ms':>7}"
          f" {'mean total':>10}")
    medians = {}
    for name in paths:
        ms = {c: float(np.median([t for r in rounds for t in r[name]["timings"][c]])) for c in STAGES}
        medians[name] = ms
        cpu_ms = float(np.median([r[name]["cpu_ms"] for r in rounds]))
        mean = float(np.mean([t for r in rounds for t in r[name]["timings"]["total"]]))
        print(f"{LABELS[name]:<28} " + " ".join(f"{ms[c]:>10.2f}" for c in STAGES) + f" {1000.0 / ms['total']:>6.1f}"
              f" {cpu_ms:>7.1f} {mean:>10.2f}")
    classical = [r["classical_ms"] for r in rounds]
    print(f"{'classical (ORB + 5-point)':<28} {'':>10} " + f"{float(np.median(classical)):>10.2f} (median ms a frame, detection to pose)")
    print("(medians over frames: the stages need not add up to the total's median; geometry runs beside the networks;\n"
          " CPU ms: median; mean total: the mean over frames, which counts the refinement's keyframes, every third frame)")
    print(f"\n{'round':<6} {'default':>8} {'metric':>8} {'network':>8} {'classical':>10} {'metric/default':>15} "
          f"{'default/classical':>18}   {'CPU ms: default':>15} {'metric':>7} {'ratio':>6}")
    ratios = []
    for i, r in enumerate(rounds):
        d, m, n, c = (r["default"]["ms"]["total"], r["metric"]["ms"]["total"], r["pose network"]["ms"]["total"],
                      r["classical_ms"])
        cd, cm = r["default"]["cpu_ms"], r["metric"]["cpu_ms"]
        ratios.append((m / d, d / c, cm / cd))
        print(f"{i + 1:<6} {d:>8.2f} {m:>8.2f} {n:>8.2f} {c:>10.2f} {m / d:>15.3f} {d / c:>18.3f}   {cd:>15.2f} {cm:>7.2f} "
              f"{cm / cd:>6.3f}")
    md, dc, cr = np.array(ratios).T
    print(f"{'median':<6} {'':>8} {'':>8} {'':>8} {'':>10} {np.median(md):>15.3f} {np.median(dc):>18.3f}   {'':>15} {'':>7} "
          f"{np.median(cr):>6.3f}")
    print(f"(wall-time spread over the rounds: metric/default {md.min():.3f}-{md.max():.3f}, default/classical "
          f"{dc.min():.3f}-{dc.max():.3f}; CPU ms: the process's CPU time a frame, both threads, median)")
    if args.json:
        from savo.utils.atomic import atomic_write_json

        atomic_write_json(args.json, {
            "cpu": cpu_name(), "frames": args.frames, "rounds": args.rounds, "stage_medians": medians,
            "per_round": [{name: r[name]["ms"] for name in paths} | {"classical_ms": r["classical_ms"]} for r in rounds],
            "metric_over_default": md.tolist(), "default_over_classical": dc.tolist(), "cpu_metric_over_default": cr.tolist(),
        })
    return 0


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


if __name__ == "__main__":
    sys.exit(main())
