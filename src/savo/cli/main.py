"""The ``savo`` command: one subcommand per job, each in its own module.

Each module ``savo.cli.<name>`` defines ``add_arguments(parser)`` and ``run(args) -> int``.
Modules are imported only when their command runs, so ``savo --help`` is instant.
User errors (:class:`savo.errors.SavoError`) print one line and exit 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# (command, module, one-line help), in the order a user meets them.
COMMANDS: list[tuple[str, str, str]] = [
    ("demo", "demo", "render a synthetic world, train on it and evaluate against baselines"),
    ("synth", "synth", "render the synthetic KITTI-shaped world with exact depth and pose"),
    ("check-data", "check_data", "walk a dataset and report missing/unreadable files before training"),
    ("prepare", "prepare", "fill the optical-flow cache of a dataset ahead of training"),
    ("train", "train", "train a model from a config preset"),
    ("model-summary", "model_summary", "parameters and FLOPs per module at the configured size"),
    ("infer", "infer", "run a checkpoint online over a video or image folder: depth + trajectory"),
    ("eval-depth", "eval_depth", "evaluate depth with the Eigen-split protocol"),
    ("eval-pose", "eval_pose", "evaluate a trajectory (KITTI odometry metrics or 5-frame snippet ATE)"),
    ("export-gt-depth", "export_gt_depth", "project KITTI raw velodyne scans into ground-truth depth maps"),
    ("export", "export", "export the per-frame networks to ONNX or TorchScript"),
    ("report", "report", "render the paper's tables from result JSON files"),
]


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="savo",
        description="Self-supervised depth and visual odometry (Sequential Adversarial VO, ICCV 2019).",
    )
    from savo import __version__

    parser.add_argument("--version", action="version", version=f"savo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module, help_text in COMMANDS:
        p = sub.add_parser(name, help=help_text, description=help_text)
        if only is None or name == only:
            importlib.import_module(f"savo.cli.{module}").add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    from savo.errors import SavoError

    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    known = {name: module for name, module, _ in COMMANDS}
    try:
        parser = build_parser(only=command if command in known else "")
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 2
        return int(importlib.import_module(f"savo.cli.{known[args.command]}").run(args) or 0)
    except SavoError as e:
        print(f"savo: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("savo: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
