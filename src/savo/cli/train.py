"""``savo train``: train a model from a config preset (see :mod:`savo.train.trainer`)."""

from __future__ import annotations

import argparse

from savo.cli import limit_openmp_spinning

EPILOG = """\
examples:
  savo train --config cpu --out runs/cpu                       # the synthetic world, on a laptop CPU
  savo train --config paper data.root=/data/kitti_raw --out runs/paper
  savo train --out runs/paper --resume                         # continue from runs/paper/checkpoints/last.pt
  savo train --config paper data.root=/data/kitti_raw --init runs/cs/checkpoints/last.pt --out runs/cs_k
  torchrun --standalone --nproc_per_node 4 -m savo.cli.main train --config paper ... --out runs/ddp

Overrides (key=value) may stand anywhere, also between options. Under torchrun,
optim.batch_size is per process: the global batch is batch_size x processes;
only rank 0 writes the run folder.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = EPILOG
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument(
        "--config",
        help="preset name (paper, cpu, ablation/baseline, ...) or YAML file; "
        "with --resume defaults to the run's own config",
    )
    parser.add_argument(
        "overrides", nargs="*", metavar="key=value", help="config overrides, e.g. data.root=/data/kitti model.use_gan=false"
    )
    parser.add_argument("--out", required=True, help="run folder: config.yaml, metrics.jsonl, checkpoints/, tb/")
    parser.add_argument("--max-steps", type=int, help="number of training iterations (overrides optim.max_steps)")
    parser.add_argument("--seed", type=int, help="random seed (overrides train.seed)")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    parser.add_argument("--init", metavar="CKPT", help="start from the model weights of another run's checkpoint")
    parser.add_argument("--device", help="auto, cpu, cuda or cuda:N (overrides train.device)")


def run(args: argparse.Namespace) -> int:
    limit_openmp_spinning()
    from savo.train.trainer import TrainOptions, train

    result = train(
        TrainOptions(
            out=args.out,
            config=args.config,
            overrides=list(args.overrides),
            max_steps=args.max_steps,
            seed=args.seed,
            resume=args.resume,
            init=args.init,
            device=args.device,
            progress=not args.quiet,
        )
    )
    if result.is_main:
        print(f"trained to step {result.step}; checkpoints in {result.checkpoint_dir}")
    return 0
