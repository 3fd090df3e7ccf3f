"""The ``savo`` command: one subcommand per job, each in its own module.

Each module ``savo.cli.<name>`` defines ``add_arguments(parser)`` and ``run(args) -> int``.
Modules are imported only when their command runs, so ``savo --help`` is instant.
User errors (:class:`savo.errors.SavoError`) print one line and exit 2.

Handled here once, for every command:

- ``key=value`` config overrides may stand anywhere on the command line, also between
  options (``savo train --config cpu data.kind=synthetic --out R data.root=W``): argparse
  takes the first run of them; the rest come back unrecognised and are appended, in order,
  to ``args.overrides`` (of the commands that take overrides);
- messages: the library logs through ``logging.getLogger(__name__)``; :func:`configure_logging`
  prints them as ``savo: <message>`` lines on stderr (``savo: warning: ...`` and
  ``savo: error: ...`` for those levels). ``--quiet`` (warnings and errors only, and no
  progress bars) and ``--verbose`` (debug messages too) go before or after the command.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import sys

# (command, module, one-line help), in the order a user meets them.
COMMANDS: list[tuple[str, str, str]] = [
    ("demo", "demo", "render a synthetic world, train on it and evaluate against baselines"),
    ("ablate", "ablate", "train the paper's ablations (Tables 3-4) with one budget each and tabulate them"),
    ("synth", "synth", "render the synthetic KITTI-shaped world with exact depth and pose"),
    ("check-data", "check_data", "walk a dataset and report missing/unreadable files before training"),
    ("prepare", "prepare", "fill the optical-flow cache of a dataset ahead of training"),
    ("train", "train", "train a model from a config preset"),
    ("model-summary", "model_summary", "parameters and FLOPs per module at the configured size"),
    ("infer", "infer", "run a checkpoint online over a video, image folder, camera or stream: depth + trajectory"),
    ("calibrate", "calibrate", "estimate a camera's intrinsics from its video alone and write them as a calib file"),
    ("adapt", "adapt", "train self-supervised on one video for a few minutes, then infer over all of it"),
    ("eval-depth", "eval_depth", "evaluate depth with the Eigen-split protocol"),
    ("eval-pose", "eval_pose", "evaluate a trajectory (KITTI odometry metrics or 5-frame snippet ATE)"),
    ("export-gt-depth", "export_gt_depth", "project KITTI raw velodyne scans into ground-truth depth maps"),
    ("export", "export", "export the per-frame networks to ONNX or TorchScript"),
    ("report", "report", "render the paper's tables from result JSON files"),
]


#: A config override ``section.key=value`` (what :func:`savo.config.apply_overrides` reads).
OVERRIDE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*=")


def _add_message_flags(parser: argparse.ArgumentParser, default) -> None:
    """``--quiet`` / ``--verbose``, on the main parser (default False) and on every command
    (default SUPPRESS, so that a flag given before the command is not reset after it)."""
    parser.add_argument(
        "-q", "--quiet", action="store_true", default=default,
        help="only warnings and errors (and no progress bars)",
    )
    parser.add_argument("-v", "--verbose", action="store_true", default=default, help="debug messages too")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    from savo import __version__

    parser = argparse.ArgumentParser(
        prog="savo",
        description="Self-supervised depth and visual odometry (Sequential Adversarial VO, ICCV 2019).",
    )
    parser.add_argument("--version", action="version", version=f"savo {__version__}")
    _add_message_flags(parser, False)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module, help_text in COMMANDS:
        p = sub.add_parser(name, help=help_text, description=help_text)
        _add_message_flags(p, argparse.SUPPRESS)
        if only is None or name == only:
            importlib.import_module(f"savo.cli.{module}").add_arguments(p)
    return parser


def parse_args(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """``parser.parse_args(argv)``, with ``key=value`` overrides accepted anywhere.

    argparse gives a ``nargs="*"`` positional only one run of consecutive values; the
    overrides after an option come back unrecognised and are appended (in command-line
    order, so a later value of a key still wins) to ``args.overrides``. Anything else
    unrecognised is the usual usage error.
    """
    args, extra = parser.parse_known_args(argv)
    if extra and hasattr(args, "overrides"):
        stray = [a for a in extra if not OVERRIDE.match(a)]
        if not stray:
            args.overrides = list(args.overrides or []) + extra
            extra = []
    if extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    if args.quiet and args.verbose:
        parser.error("--quiet and --verbose exclude each other")
    return args


class _MessageLines(logging.Handler):
    """``savo: <message>`` (``savo: warning: ...``, ``savo: error: ...``, ``savo: debug: ...``)
    on the stderr of the moment (tests swap sys.stderr); above a tqdm bar while one is drawn."""

    PREFIX = {logging.DEBUG: "debug: ", logging.INFO: "", logging.WARNING: "warning: "}

    def emit(self, record: logging.LogRecord) -> None:
        try:
            prefix = "error: " if record.levelno >= logging.ERROR else self.PREFIX.get(record.levelno, "")
            line = f"savo: {prefix}{record.getMessage()}"
            tqdm = sys.modules.get("tqdm")  # never imported here: only a running bar matters
            if tqdm is not None and getattr(tqdm.tqdm, "_instances", None):
                tqdm.tqdm.write(line, file=sys.stderr)
            else:
                print(line, file=sys.stderr, flush=True)
        except Exception:
            self.handleError(record)


def configure_logging(quiet: bool = False, verbose: bool = False) -> None:
    """Print what the library logs under ``savo`` as ``savo: ...`` lines on stderr: info and
    above by default, warnings and errors only with ``quiet``, debug too with ``verbose``."""
    logger = logging.getLogger("savo")
    if not any(isinstance(h, _MessageLines) for h in logger.handlers):
        logger.addHandler(_MessageLines())
    logger.setLevel(logging.WARNING if quiet else logging.DEBUG if verbose else logging.INFO)


def main(argv: list[str] | None = None) -> int:
    from savo.errors import SavoError

    argv = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    known = {name: module for name, module, _ in COMMANDS}
    try:
        parser = build_parser(only=command if command in known else "")
        args = parse_args(parser, argv)
        configure_logging(args.quiet, args.verbose)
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
