"""``savo check-data --config PRESET [KEY=VALUE ...] [--quick]``: report dataset problems before training.

Exits 0 when the dataset is usable, 1 when problems were found (each printed with its
file path), 2 on a config error.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=None, help="preset name or YAML file (default: the built-in defaults)")
    parser.add_argument(
        "overrides", nargs="*", metavar="KEY=VALUE", help="config overrides, e.g. data.root=/data/kitti"
    )
    parser.add_argument("--quick", action="store_true", help="only check that files exist (no image decoding)")
    parser.add_argument("--workers", type=int, default=None, help="decoding threads (default: all cores)")


def run(args: argparse.Namespace) -> int:
    from savo.config import load_config
    from savo.data.check import check_dataset

    if args.workers is not None and args.workers < 1:
        from savo.errors import ArgumentError

        raise ArgumentError(f"--workers must be at least 1 (decoding threads; leave it out for all cores), got {args.workers}")
    cfg = load_config(args.config, args.overrides)
    report = check_dataset(cfg, quick=args.quick, workers=args.workers)
    print(report.format())
    return 0 if report.ok else 1
