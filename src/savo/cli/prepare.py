"""``savo prepare --config PRESET [KEY=VALUE ...] [--workers N]``: fill the optical-flow cache.

Computes the optical flow (``data.flow_method``) of every frame pair the train and val clips use, on the
un-augmented network-size frames, into ``data.flow_cache`` (see :mod:`savo.data.flow_cache`;
the job is :func:`savo.data.prepare.prepare_flow_cache`).
Already cached pairs are skipped, so an interrupted run continues where it stopped.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=None, help="preset name or YAML file (default: the built-in defaults)")
    parser.add_argument(
        "overrides", nargs="*", metavar="KEY=VALUE", help="config overrides, e.g. data.flow_cache=/data/flows"
    )
    parser.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")


def run(args: argparse.Namespace) -> int:
    from savo.config import load_config
    from savo.data.prepare import prepare_flow_cache

    if args.workers is not None and args.workers < 1:
        from savo.errors import ArgumentError

        raise ArgumentError(f"--workers must be at least 1 (processes; leave it out for all cores), got {args.workers}")
    cfg = load_config(args.config, args.overrides)
    result = prepare_flow_cache(cfg, workers=args.workers, progress=False if args.quiet else None)
    print(f"flow cache {result.cache_dir}: {result.pairs} frame pairs, {result.computed} computed, "
          f"{result.pairs - result.computed} already cached")
    return 0
