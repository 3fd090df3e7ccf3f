"""``savo eval-depth``: depth metrics with the Eigen-split protocol (Table 1).

Predictions come from a ``.npy`` file (N disparities, or depths with ``--pred-is-depth``,
in the order of the ground truth) or from a checkpoint run over the split; ground truth
from a ``gt_depths.npz`` (``savo export-gt-depth``), from KITTI raw directly (with a
checkpoint and no ``--gt-npz``), or from a folder of dense KITTI depth PNGs (synthetic).
"""

from __future__ import annotations

import argparse
from pathlib import Path

DEFAULT_CAP = 80.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    src = parser.add_argument_group("predictions")
    src.add_argument("--pred-npy", type=Path, metavar="FILE",
                     help="predictions (N, h, w) .npy: disparities, or depths with --pred-is-depth")
    src.add_argument("--pred-is-depth", action="store_true", help="the predictions are depths, not disparities")
    src.add_argument("--checkpoint", type=Path, metavar="CKPT", help="predict with this checkpoint instead")
    src.add_argument("--data-root", type=Path, metavar="KITTI_RAW", help="KITTI raw root (with --checkpoint)")
    src.add_argument("--split", default="eigen", choices=["eigen"], help="test split (with --checkpoint)")
    src.add_argument("--device", default="cpu", help="device for --checkpoint (cpu, cuda, cuda:1, ...)")
    gt = parser.add_argument_group("ground truth")
    gt.add_argument("--gt-npz", type=Path, metavar="FILE", help="gt_depths.npz of savo export-gt-depth")
    gt.add_argument("--gt-dir", type=Path, metavar="DIR",
                    help="folder of dense KITTI depth PNGs (e.g. DIR/sequences/NN/depth), sorted by name")
    proto = parser.add_argument_group("protocol")
    caps = proto.add_mutually_exclusive_group()
    caps.add_argument("--max-depth", type=float, metavar="M", help=f"cap in metres (default {DEFAULT_CAP:g})")
    caps.add_argument("--caps", type=float, nargs="+", metavar="M", help="several caps, e.g. --caps 50 80")
    proto.add_argument("--min-depth", type=float, default=1e-3, metavar="M", help="minimum depth (default 1e-3)")
    crop = proto.add_mutually_exclusive_group()
    crop.add_argument("--garg-crop", dest="garg_crop", action="store_true", default=None,
                      help="apply Garg's crop (default for --gt-npz / KITTI raw)")
    crop.add_argument("--no-garg-crop", dest="garg_crop", action="store_false",
                      help="evaluate the whole image (default for --gt-dir)")
    proto.add_argument("--no-median-scaling", action="store_true",
                       help="no per-image median scaling (for metric-scale predictions)")
    parser.add_argument("--json", type=Path, metavar="OUT", help="write the metrics as JSON")


def _predictor():
    # The model side lives in savo.infer.evaluation (imported only when a checkpoint is used).
    # Contract: predict_split_depths(checkpoint, data_root, split, device=...) returns
    # disparities (N, h, w), one per line of the split's test-file list, in order, in the
    # model's unknown scale (median scaling applies).
    from savo.errors import SavoError

    try:
        from savo.infer.evaluation import predict_split_depths
    except ModuleNotFoundError as e:
        if e.name not in ("savo.infer", "savo.infer.evaluation"):
            raise
        raise SavoError("evaluating a --checkpoint needs savo.infer.evaluation, which this installation lacks; "
                        "pass saved predictions with --pred-npy instead") from None
    return predict_split_depths


def run(args: argparse.Namespace) -> int:
    from savo.errors import ArgumentError, SavoError
    from savo.eval.depth_metrics import (
        DEPTH_METRIC_KEYS,
        DEPTH_METRIC_TITLES,
        evaluate_depth,
        load_depth_png_dir,
        load_predictions,
    )
    from savo.eval.tables import Table, to_text
    from savo.eval.velodyne import export_gt_depths, load_gt_depths, read_eigen_test_files, split_file
    from savo.utils.atomic import atomic_write_json

    if (args.pred_npy is None) == (args.checkpoint is None):
        raise SavoError("give exactly one of --pred-npy FILE or --checkpoint CKPT")
    if args.gt_npz is not None and args.gt_dir is not None:
        raise SavoError("give only one of --gt-npz and --gt-dir")
    if args.checkpoint is not None and args.data_root is None:
        raise SavoError("--checkpoint needs --data-root KITTI_RAW")
    predict = _predictor() if args.checkpoint is not None else None  # fail early, before the GT work
    if args.json is not None and args.json.is_dir():
        raise ArgumentError(f"--json {args.json}: is a folder; expected the name of the JSON file to write")
    engine = None
    if args.checkpoint is not None:
        # Load the checkpoint before the ground truth: a damaged file fails in a second, not
        # after the velodyne projection.
        from savo.infer.engine.odometry import Odometry
        from savo.infer.stream.options import check_device

        check_device(args.device)
        engine = Odometry.from_checkpoint(args.checkpoint, device=args.device)

    if args.gt_dir is not None:
        gt, _ = load_depth_png_dir(args.gt_dir)
        source = str(args.gt_dir)
    elif args.gt_npz is not None:
        gt = load_gt_depths(args.gt_npz)
        source = str(args.gt_npz)
    elif args.checkpoint is not None:
        gt = export_gt_depths(args.data_root, read_eigen_test_files(split_file(args.split)))
        source = f"{args.data_root} ({args.split} split)"
    else:
        raise SavoError("give the ground truth: --gt-npz FILE or --gt-dir DIR")
    garg_crop = args.garg_crop if args.garg_crop is not None else args.gt_dir is None

    if args.checkpoint is not None:
        preds = list(predict(engine, args.data_root, args.split, device=args.device))
        pred_is_depth, pred_source = False, str(args.checkpoint)
    else:
        preds, pred_is_depth, pred_source = load_predictions(args.pred_npy), args.pred_is_depth, str(args.pred_npy)
    if len(preds) != len(gt):
        raise SavoError(f"{pred_source}: {len(preds)} predictions for {len(gt)} ground-truth maps in {source}")

    caps = args.caps or [args.max_depth if args.max_depth is not None else DEFAULT_CAP]
    results = []
    for cap in caps:
        results.append(
            evaluate_depth(gt, preds, min_depth=args.min_depth, max_depth=cap, garg_crop=garg_crop,
                           median_scaling=not args.no_median_scaling, pred_is_depth=pred_is_depth)
        )

    notes = ["Garg crop" if garg_crop else "full image",
             "median scaling" if not args.no_median_scaling else "no scaling"]
    table = Table(
        title=f"Depth: {results[0]['n']} images of {source} ({', '.join(notes)})",
        headers=["Cap"] + list(DEPTH_METRIC_TITLES),
        rows=[[f"{r['cap']:g}m"] + [f"{r[k]:.3f}" for k in DEPTH_METRIC_KEYS] for r in results],
    )
    print(to_text(table), end="")
    if args.json:
        if len(results) == 1:
            payload = results[0]
        else:
            payload = {f"{r['cap']:g}": r for r in results}
        atomic_write_json(args.json, payload)
        print(f"wrote {args.json}")
    return 0
