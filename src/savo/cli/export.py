"""``savo export``: the per-frame networks of a checkpoint as ONNX or TorchScript (see :mod:`savo.infer.export`)."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, metavar="CKPT", help="savo checkpoint (.pt)")
    parser.add_argument("--format", required=True, choices=["onnx", "torchscript"], help="export format")
    parser.add_argument("--out", required=True, metavar="FILE", help="output file (with --per-network: FILE's stem + .NET.ext)")
    parser.add_argument("--opset", type=int, default=17, help="ONNX opset (default 17)")
    parser.add_argument(
        "--per-network", action="store_true",
        help="one file per network (flow_lstm, depth, pose) instead of one step graph with explicit state",
    )
    parser.add_argument("--no-verify", action="store_true", help="skip the check of the exported files against PyTorch")


def run(args: argparse.Namespace) -> int:
    from savo.infer.export import export_model

    info = export_model(
        args.checkpoint, args.out, args.format, opset=args.opset, per_network=args.per_network, verify=not args.no_verify
    )
    for g in info["graphs"]:
        ins = ", ".join(f"{k}{tuple(v)}" for k, v in g["inputs"].items())
        outs = ", ".join(f"{k}{tuple(v)}" for k, v in g["outputs"].items())
        diff = g.get("max_abs_diff")
        check = "" if diff is None else f"  [max |diff| vs torch {diff:.2e}]"
        print(f"{g['file']}: ({ins}) -> ({outs}){check}")
    return 0
