"""``savo report``: render the paper's Tables 1-4 from result JSON files.

The result schema is documented in :mod:`savo.eval.report`.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("results", nargs="+", type=Path, metavar="RESULTS",
                        help="result JSON files (schema: savo.eval.report)")
    parser.add_argument("--format", default="markdown", choices=["markdown", "latex", "both"],
                        help="output format (default: markdown)")
    parser.add_argument("--out", type=Path, metavar="FILE", help="write to FILE (atomically) instead of stdout")


def run(args: argparse.Namespace) -> int:
    from savo.eval.report import load_results, render_report
    from savo.utils.atomic import atomic_write_text

    text = render_report(load_results(args.results), args.format)
    if args.out:
        atomic_write_text(args.out, text)
        print(f"wrote {args.out}")
    else:
        print(text, end="")
    return 0
