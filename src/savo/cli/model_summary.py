"""``savo model-summary``: parameters and MACs per network at the configured image size."""

from __future__ import annotations

import argparse
import json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=None, metavar="PRESET_OR_FILE", help="config preset name or YAML file (default: paper settings)")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="config overrides, e.g. data.height=64 model.use_gan=false")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON instead of a table")


def run(args: argparse.Namespace) -> int:
    from savo.config import load_config
    from savo.models.summary import format_summary, summarize

    cfg = load_config(args.config, args.overrides)
    summary = summarize(cfg)
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0
