"""``savo demo``: render a synthetic world, train on it within a time budget, evaluate
against baselines (see :mod:`savo.demo.pipeline`)."""

from __future__ import annotations

import argparse

from savo.cli import limit_openmp_spinning


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder: report.md, report.json, figures, train/, data/")
    parser.add_argument(
        "--minutes", type=float, default=10.0,
        help="wall-clock budget of the whole demo (render, train, evaluate); default 10. "
        "Below 5 a smaller world is rendered (a quick look that learns little)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the rendered world and of training (default 0)")
    parser.add_argument("--device", default="auto", help="auto (default), cpu, cuda or cuda:N")
    parser.add_argument("--config", default="cpu", help="training preset or YAML file (default: cpu)")
    parser.add_argument(
        "--extra-train", type=int, metavar="N",
        help="render N more training sequences after the held-out ones (the validation and test sequences "
        "stay the same; default: the world's own)",
    )
    parser.add_argument("--max-steps", type=int, help="cap on the training steps (default: the config's optim.max_steps)")
    parser.add_argument(
        "--export-weights", metavar="FILE",
        help="also write the trained model's weights-only checkpoint here (how savo's shipped default weights, "
        "src/savo/weights/savo_synthetic_cpu.pt, are made)",
    )
    parser.add_argument(
        "overrides", nargs="*", metavar="key=value", help="config overrides, e.g. optim.lr=1e-4 data.synth.frames=150"
    )


def run(args: argparse.Namespace) -> int:
    limit_openmp_spinning()
    from savo.demo.pipeline import DemoOptions, run_demo

    result = run_demo(
        DemoOptions(
            out=args.out,
            minutes=args.minutes,
            seed=args.seed,
            device=args.device,
            config=args.config,
            overrides=list(args.overrides),
            max_steps=args.max_steps,
            extra_train=args.extra_train,
            progress=not args.quiet,  # --quiet: no progress bars, no phase lines
        )
    )
    if args.export_weights:
        from savo.train.checkpoint import export_weights

        trained = result.out / result.report["info"]["checkpoint"]
        print(f"weights: {export_weights(trained, args.export_weights)}")
    print(result.report["verdict"]["summary"])
    print(f"report: {result.out / 'report.md'}")
    return 0
