"""Seconds per training iteration (and per synthesised view) at the paper and CPU presets.

One iteration is what ``savo train`` runs per step (:class:`savo.train.step.TrainStep`):
generator forward over ``batch`` clips of ``L`` frames, discriminator update (where the
preset has the GAN), generator update with every loss term. A preset that trains without
the GAN (the CPU preset, ``model.use_gan=false``) is also timed with it (a second row, GAN
on): the model that issue 11's figures and the older rows of the benchmark table were
measured on (docs/experiments/runs.md, "The benchmark table, in full").
Data loading is left out: the batch is a fixed random one already on the device (smooth
random images, random flows, KITTI-like K), so the figure is the network cost. A
synthesised view is one warped target frame: ``s/view = s/iteration / (batch * (L - 1))``.

Usage::

    python benchmarks/train_step.py                    # paper + cpu presets, on the CPU
    python benchmarks/train_step.py --presets cpu --iters 10
    python benchmarks/train_step.py --device cuda --amp bf16
    python benchmarks/train_step.py --presets cpu --amp none   # the CPU preset in fp32
    OMP_WAIT_POLICY=PASSIVE python benchmarks/train_step.py --presets cpu   # as savo trained before

OpenMP's waiting threads are set up as ``savo train`` sets them
(:func:`savo.cli.limit_openmp_spinning`: a bounded spin, ``GOMP_SPINCOUNT=100000``) unless
``OMP_WAIT_POLICY`` or ``GOMP_SPINCOUNT`` is set; the first line says which.

``--amp preset`` (the default) times each preset as it trains: its ``train.amp`` (the CPU
preset's ``auto`` is bf16 on a CPU with AMX / AVX512-BF16, fp32 elsewhere) and its
``train.channels_last``; any other ``--amp`` replaces the preset's.

The paper preset is slow on a laptop CPU (tens of seconds per iteration): by default it
gets 1 warm-up and 2 timed iterations, the others 2 and 5.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from savo.cli import limit_openmp_spinning  # imports no torch

# As `savo train` does, before torch loads OpenMP: waiting threads spin briefly, then sleep.
limit_openmp_spinning()

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from savo.config import load_config  # noqa: E402
from savo.models.sequence_model import SequenceModel  # noqa: E402
from savo.train.distributed import DistContext, resolve_device  # noqa: E402
from savo.train.optim import build_discriminator_optimizer, build_generator_optimizer, build_scheduler  # noqa: E402
from savo.train.step import TrainStep, make_scaler, resolve_amp  # noqa: E402


def fake_batch(batch: int, seq_len: int, height: int, width: int, device: torch.device) -> dict:
    g = torch.Generator().manual_seed(0)
    coarse = torch.rand(batch * seq_len, 3, height // 8, width // 8, generator=g)
    images = F.interpolate(coarse, size=(height, width), mode="bilinear", align_corners=False)
    images = images.reshape(batch, seq_len, 3, height, width)
    flows = 0.01 * torch.randn(batch, seq_len, 2, height, width, generator=g)
    K = torch.tensor([[0.58 * width, 0, width / 2 - 0.5], [0, 1.92 * height, height / 2 - 0.5], [0, 0, 1]])
    return {"images": images.to(device), "flows": flows.to(device), "K": K.expand(batch, 3, 3).contiguous().to(device)}


def time_preset(
    preset: str, device: torch.device, warmup: int, iters: int, amp: str, gan: bool | None = None, extra: tuple[str, ...] = ()
) -> dict:
    """Time one preset; ``gan`` True / False overrides its ``model.use_gan``; ``extra`` are
    dotted config overrides (KEY=VALUE) applied to every preset."""
    overrides = list(extra) + ([] if amp == "preset" else [f"train.amp={amp}"])
    if gan is not None:
        overrides.append(f"model.use_gan={str(gan).lower()}")
    cfg = load_config(preset, overrides)
    amp, _ = resolve_amp(cfg.train.amp, device)
    cfg.train.amp = amp
    torch.manual_seed(0)
    model = SequenceModel.from_config(cfg)
    disc = model.discriminator
    model.discriminator = None
    fmt = torch.channels_last if cfg.train.channels_last else torch.preserve_format
    model.to(device, memory_format=fmt)
    optimizers = {"generator": build_generator_optimizer(model.parameters(), cfg.optim)}
    schedulers = {"generator": build_scheduler(optimizers["generator"], cfg.optim)}
    scalers = {"generator": make_scaler(amp, device)}
    if disc is not None:
        disc.to(device, memory_format=fmt)
        optimizers["discriminator"] = build_discriminator_optimizer(disc.parameters(), cfg.optim)
        schedulers["discriminator"] = build_scheduler(optimizers["discriminator"], cfg.optim)
        scalers["discriminator"] = make_scaler(amp, device)
    step = TrainStep(cfg, model, disc, optimizers, schedulers, scalers, DistContext(device=device))
    d = cfg.data
    b = cfg.optim.batch_size
    batch = fake_batch(b, d.seq_len, d.height, d.width, device)
    times = []
    for i in range(warmup + iters):
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        t0 = time.perf_counter()
        result = step(batch)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        if i >= warmup:
            times.append(time.perf_counter() - t0)
        if result.skipped:
            raise RuntimeError(f"{preset}: iteration skipped ({result.reason})")
    s_iter = statistics.median(times)
    return {
        "preset": preset,
        "gan": cfg.model.use_gan,
        "batch": b,
        "L": d.seq_len,
        "size": f"{d.height}x{d.width}",
        "widths": "/".join(map(str, cfg.model.encoder_channels)),
        "precision": ("bf16" if amp == "bf16" else "fp16" if amp == "fp16" else "fp32")
        + ("+cl" if cfg.train.channels_last else ""),
        "s_iter": s_iter,
        "s_view": s_iter / (b * (d.seq_len - 1)),
        "iters": len(times),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--presets", nargs="+", default=["paper", "cpu"])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--amp", default="preset", choices=["preset", "none", "bf16", "fp16", "auto"])
    parser.add_argument("--iters", type=int, help="timed iterations per preset (default: paper 2, others 5)")
    parser.add_argument("--warmup", type=int, help="warm-up iterations (default: paper 1, others 2)")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides for every preset")
    parser.add_argument("--gan", choices=["both", "preset"], default="both", help="also time a GAN-off preset with the GAN")
    args = parser.parse_args()
    device = resolve_device(args.device)
    waiting = ", ".join(f"{k}={os.environ[k]}" for k in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT") if k in os.environ)
    print(f"device {device}, torch {torch.__version__}, {torch.get_num_threads()} threads, amp {args.amp}, {waiting}")
    rows = []
    for preset in args.presets:
        slow = preset.startswith("paper") and device.type == "cpu"
        iters = args.iters or (2 if slow else 5)
        warmup = args.warmup if args.warmup is not None else (1 if slow else 2)
        rows.append(time_preset(preset, device, warmup, iters, args.amp, extra=tuple(args.set)))
        if not rows[-1]["gan"] and args.gan == "both":
            rows.append(time_preset(preset, device, warmup, iters, args.amp, gan=True, extra=tuple(args.set)))
    header = (
        f"{'preset':<10} {'GAN':>4} {'batch':>5} {'L':>3} {'size':>8} {'encoder widths':>24} {'precision':>10} "
        f"{'s/iter':>9} {'ms/view':>9} {'n':>3}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r['preset']:<10} {'on' if r['gan'] else 'off':>4} {r['batch']:>5} {r['L']:>3} {r['size']:>8} "
            f"{r['widths']:>24} {r['precision']:>10} "
            f"{r['s_iter']:>9.3f} {1000 * r['s_view']:>9.1f} {r['iters']:>3}"
        )


if __name__ == "__main__":
    main()
