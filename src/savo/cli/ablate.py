"""``savo ablate``: train the ablations of the paper's Tables 3-4 with one budget each and
tabulate them (see :mod:`savo.demo.ablate`)."""

from __future__ import annotations

import argparse
import os

from savo.cli import limit_openmp_spinning

PRESETS = ("baseline", "code", "code_gan", "code_lstm", "code_gan_lstm", "full")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder: ablation.json, ablation.md, runs/, data/")
    parser.add_argument("--minutes", type=float, default=5.0,
                        help="wall-clock budget of each run (one preset, one seed), as savo demo's --minutes (default 5)")
    parser.add_argument("--presets", nargs="+", metavar="NAME", default=list(PRESETS),
                        help=f"ablation presets of configs/ablation/ (default: all six: {' '.join(PRESETS)})")
    parser.add_argument("--seeds", type=int, default=1, help="training seeds per preset (default 1)")
    parser.add_argument("--max-steps", type=int,
                        help="cap on each run's training steps, as savo demo's (default: the config's optim.max_steps); "
                        "with a --minutes the runs do not reach, every row trains the same steps")
    parser.add_argument("--config", default="cpu", help="base config the presets' switches apply to (default: cpu)")
    parser.add_argument("--device", default="auto", help="auto (default), cpu, cuda or cuda:N")
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides applied to every run")


def run(args: argparse.Namespace) -> int:
    limit_openmp_spinning()
    from savo.demo.ablate import AblateOptions, run_ablation

    run_ablation(
        AblateOptions(
            out=args.out,
            minutes=args.minutes,
            presets=list(args.presets),
            seeds=args.seeds,
            config=args.config,
            overrides=list(args.overrides),
            device=args.device,
            max_steps=args.max_steps,
            progress=not getattr(args, "quiet", False),
        )
    )
    print(f"ablation: {os.path.join(args.out, 'ablation.md')}")
    return 0
