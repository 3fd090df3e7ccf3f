"""Milliseconds per frame of the online pipeline (``savo.Odometry.step``), by stage.

One frame = resize to the network size + grey (``preprocess``), Farneback flow against the
previous frame (``flow``), FlowEncoder (``encoder``), one CodeLSTM step and the pose glue
(``lstm``), DepthNet (``depth``), PoseMaskNet pose head on (previous, new) RGBD
(``pose``), the geometric pose stage on its own thread (``geometry``: DIS flow at half the
native resolution and the essential matrix, beside the networks; ``scale``: the step's
length from the depth; only in the ``auto`` variant, :mod:`savo.infer.engine.geometric_pose`);
``total`` is the whole step, batch 1, under ``torch.inference_mode()``. The default
``savo infer`` path with the shipped weights, beside the classical pipeline, is timed by
``benchmarks/real_video_speed.py``.
The paper reports 18 ms per frame on a GTX 1080Ti (Sec. 4.1); it does not say whether
its figure includes the optical flow.

Frames: the real KITTI odometry images of ``../shared/data`` (1226x370 grey, replicated to
RGB) when present, else a smooth random 1242x375 texture panning sideways. Weights are
random (speed does not depend on them). The first ``--warmup`` frames are dropped; the
figures are medians over ``--frames`` frames.

Usage::

    python benchmarks/infer_speed.py                       # paper + cpu presets at 128x416, CPU
    python benchmarks/infer_speed.py --presets cpu --size 64x192
    python benchmarks/infer_speed.py --device cuda --frames 100
    python benchmarks/infer_speed.py --threads 1           # torch intra-op threads
    python benchmarks/infer_speed.py --onnx                # + the exported graph in onnxruntime
    python benchmarks/infer_speed.py --onnx --onnx-int8    # + its int8 copy (static quantisation)
    python benchmarks/infer_speed.py --variants fp32-serial auto   # old path beside the default

Variants (``--variants``, default ``fp32-serial auto``): ``fp32-serial`` is the landed
path (fp32, Farneback then the networks), ``fp32`` adds the flow overlap (Farneback on a
second thread beside DepthNet's encoder), ``bf16`` is bf16 autocast + channels-last with
the overlap, ``auto`` is what ``savo infer`` does by default on this machine (its precision,
BatchNorm folded into the convolutions: ``savo.models.layers.fold_batchnorm``, and the
geometric pose beside the networks), ``auto-network`` is ``auto`` with ``--pose network``
(the flow overlap instead of the geometry).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

import numpy as np
import torch

from savo.config import load_config
from savo.infer.engine.frame import STAGES
from savo.infer.engine.odometry import Odometry
from savo.models.sequence_model import SequenceModel

REPO = Path(__file__).resolve().parents[1]


def load_frames(n: int) -> tuple[list[np.ndarray], str, np.ndarray]:
    """(frames, what they are, their (3, 3) intrinsics at the native size)."""
    seq = Path(os.environ.get("SAVO_DATA", REPO.parent / "shared" / "data")) / "kitti_odometry/sequences/06"
    files = sorted((seq / "image_0").glob("*.png")) if (seq / "image_0").is_dir() else []
    if files:
        from savo.io.kitti import intrinsics_from_calib, read_image

        frames = [read_image(files[i % len(files)]) for i in range(min(n, len(files)))]
        while len(frames) < n:  # play back and forth so consecutive frames stay neighbours
            frames += frames[-2::-1][: n - len(frames)]
        K = intrinsics_from_calib(seq / "calib.txt", "image_0")
        return frames, f"KITTI odometry 06 ({frames[0].shape[1]}x{frames[0].shape[0]})", K
    import cv2

    rng = np.random.default_rng(0)
    h, w = 375, 1242
    big = cv2.GaussianBlur((rng.random((h, w + 4 * n, 3)) * 255).astype(np.uint8), (0, 0), 3.0)
    K = np.array([[718.9, 0.0, (w - 1) / 2], [0.0, 718.9, (h - 1) / 2], [0.0, 0.0, 1.0]])  # KITTI-like
    return [np.ascontiguousarray(big[:, 4 * i : 4 * i + w]) for i in range(n)], f"synthetic ({w}x{h})", K


VARIANTS = {  # name: (precision, overlap_flow, fold_batchnorm, pose)
    "fp32-serial": ("fp32", False, False, "network"),
    "fp32": ("fp32", True, False, "network"),
    "bf16": ("bf16", True, False, "network"),
    "auto": ("auto", True, True, "geometric"),
    "auto-network": ("auto", True, True, "network"),
}


def time_preset(
    preset: str, size: tuple[int, int], device: str, frames: list[np.ndarray], warmup: int, variant: str = "auto",
    K: np.ndarray | None = None,
) -> dict:
    cfg = load_config(preset, [f"data.height={size[0]}", f"data.width={size[1]}"])
    torch.manual_seed(0)
    model = SequenceModel.from_config(cfg)
    model.discriminator = None  # never runs at inference
    params = sum(p.numel() for p in model.parameters())
    precision, overlap, fold, pose = VARIANTS[variant]
    engine = Odometry(model, cfg, device=device, precision=precision, overlap_flow=overlap, fold_batchnorm=fold, K=K, pose=pose)
    for f in frames:
        engine.step(f)
    engine.close()
    # Frame 0 has no pose; the warm-up frames include it.
    ms = engine.median_timings(skip_first=max(warmup, 1))
    return {
        "preset": preset,
        "variant": variant,
        "precision": engine.precision,
        "overlap_flow": engine.overlap_flow,
        "size": f"{size[0]}x{size[1]}",
        "params_M": params / 1e6,
        "ms": ms,
        "fps": 1000.0 / ms["total"] if ms["total"] > 0 else None,
        "net_ms": sum(ms[k] for k in ("encoder", "lstm", "depth", "pose")),
        "pose": engine.pose_mode,
    }


def _int8_copy(src: Path, dst: Path, feeds: dict[str, np.ndarray]) -> None:
    """``src`` quantised to int8 by onnxruntime (static, QDQ, per-channel weights; u8
    activations with ``reduce_range``, the form for CPUs without VNNI), calibrated on ``feeds``."""
    import logging

    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Feeds(CalibrationDataReader):
        def __init__(self) -> None:
            self.left = iter([feeds])

        def get_next(self) -> dict[str, np.ndarray] | None:
            return next(self.left, None)

    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)  # the quantiser warns about every shape tensor it skips
    try:
        pre = dst.with_suffix(".pre.onnx")
        quant_pre_process(str(src), str(pre))
        quantize_static(str(pre), str(dst), Feeds(), quant_format=QuantFormat.QDQ, per_channel=True, reduce_range=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8)
    finally:
        root.setLevel(level)


def time_onnx_step(preset: str, size: tuple[int, int], frames: int, warmup: int, int8: bool = False) -> dict[str, float]:
    """Median ms of the exported ONNX step graph (networks only) in onnxruntime on the CPU:
    ``{"fp32": ms}``, and ``"int8"`` (its statically quantised copy) with ``int8``."""
    import tempfile
    import time

    import onnxruntime as ort

    from savo.infer.export import export_model
    from savo.train.checkpoint import make_checkpoint, save_checkpoint

    cfg = load_config(preset, [f"data.height={size[0]}", f"data.width={size[1]}"])
    torch.manual_seed(0)
    model = SequenceModel.from_config(cfg)
    rng = np.random.default_rng(0)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = save_checkpoint(Path(tmp) / "m.pt", make_checkpoint(step=0, config=cfg, model=model))
        fp32, int8_path = Path(tmp) / "step.onnx", Path(tmp) / "step.int8.onnx"
        export_model(ckpt, fp32, "onnx", verify=False)
        sessions = {"fp32": ort.InferenceSession(str(fp32), providers=["CPUExecutionProvider"])}
        feeds = {
            i.name: rng.random([1 if d == "B" else d for d in i.shape]).astype(np.float32)
            for i in sessions["fp32"].get_inputs()
        }
        feeds["prev_depth"] += 1.0
        if int8:
            _int8_copy(fp32, int8_path, feeds)
            sessions["int8"] = ort.InferenceSession(str(int8_path), providers=["CPUExecutionProvider"])
        for name, session in sessions.items():
            times = []
            for k in range(warmup + frames):
                t = time.perf_counter()
                session.run(None, feeds)
                if k >= warmup:
                    times.append(1000.0 * (time.perf_counter() - t))
            out[name] = float(np.median(times))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--presets", nargs="+", default=["paper", "cpu"])
    p.add_argument("--size", default="128x416", help="HxW network size (default 128x416, the paper's)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--frames", type=int, default=30, help="timed frames (after the warm-up)")
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--threads", type=int, help="torch.set_num_threads (default: torch's choice)")
    p.add_argument("--onnx", action="store_true", help="also time the exported ONNX step graph in onnxruntime (CPU)")
    p.add_argument("--onnx-int8", action="store_true",
                   help="with --onnx: also its int8 copy (onnxruntime static quantisation; speed only, random weights)")
    p.add_argument("--json", type=Path, help="also write the results here")
    p.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=["fp32-serial", "auto"],
                   help="engine variants to time (see the module docstring)")
    args = p.parse_args(argv)
    if args.threads is not None and args.threads < 1:
        p.error(f"--threads must be at least 1, got {args.threads}")
    if args.onnx_int8 and not args.onnx:
        p.error("--onnx-int8 needs --onnx")
    if args.threads:
        torch.set_num_threads(args.threads)
    h, w = (int(v) for v in args.size.lower().split("x"))
    frames, what, K = load_frames(args.frames + args.warmup)
    results = [time_preset(pr, (h, w), args.device, frames, args.warmup, v, K) for pr in args.presets for v in args.variants]
    if args.onnx:
        for r in results:
            if r["variant"] == args.variants[0]:
                onnx_ms = time_onnx_step(r["preset"], (h, w), args.frames, args.warmup, int8=args.onnx_int8)
                r["onnx_net_ms"] = onnx_ms["fp32"]
                if "int8" in onnx_ms:
                    r["onnx_int8_net_ms"] = onnx_ms["int8"]

    dev = args.device
    if dev.startswith("cuda") and torch.cuda.is_available():
        dev = f"{dev} ({torch.cuda.get_device_name(torch.device(dev))})"
    print(
        f"savo online inference, batch 1, {what} frames, device {dev}, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads, {os.cpu_count()} CPUs ({platform.processor() or platform.machine()})"
    )
    print(f"median ms/frame over {args.frames} frames after {args.warmup} warm-up frames")
    cols = list(STAGES)
    header = (f"{'preset':<8} {'variant':<12} {'size':>8} {'params':>8} " + " ".join(f"{c:>10}" for c in cols)
              + f" {'networks':>9} {'fps':>6}")
    print(header)
    print("-" * len(header))
    for r in results:
        name = r["variant"] + (f"({r['precision']})" if r["variant"] == "auto" else "")
        row = (f"{r['preset']:<8} {name:<12} {r['size']:>8} {r['params_M']:>7.2f}M "
               + " ".join(f"{r['ms'][c]:>10.2f}" for c in cols))
        print(row + f" {r['net_ms']:>9.2f} {r['fps']:>6.1f}")
    print("(each column is a median over frames, so the stages need not add up to the total's median)")
    for r in results:
        if "onnx_net_ms" in r:
            print(f"{r['preset']}: ONNX step graph in onnxruntime (networks only): {r['onnx_net_ms']:.2f} ms/frame")
        if "onnx_int8_net_ms" in r:
            print(f"{r['preset']}: the same graph quantised to int8: {r['onnx_int8_net_ms']:.2f} ms/frame")
    print("paper (Sec. 4.1): 18 ms/frame on one GTX 1080Ti")
    if args.json:
        from savo.utils.atomic import atomic_write_json

        atomic_write_json(args.json, {"device": dev, "frames": what, "threads": torch.get_num_threads(), "results": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
