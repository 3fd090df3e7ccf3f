"""``savo adapt``: train self-supervised on one video for a few minutes, then infer over it
(see :mod:`savo.infer.adapt`)."""

from __future__ import annotations

import argparse

from savo.cli import limit_openmp_spinning

EPILOG = """\
examples:
  savo adapt --input drive.mp4 --out out/drive --fx 720 --minutes 5
  savo adapt --input kitti_odometry/sequences/07/image_0 --calib kitti_odometry/sequences/07/calib.txt \\
      --out out/07 --minutes 10 --camera-height 1.65
  savo adapt --input frames/ --out out/mine --fx 500 --checkpoint runs/paper/checkpoints/best.pt optim.lr=1e-4

The architecture, image size, losses and optimiser settings come from the checkpoint's
config (default: the weights shipped with savo); key=value overrides apply on top (not
to model.* or the data source). No ground truth is read. Before training the geometric stage runs
over the video: its confident poses and triangulated depths become extra, confidence-weighted
loss terms (loss.lambda_geo_depth/rot/trans; --no-geometry-targets: off). The last 10 % of a
long enough video is held out of training and measures the photometric error before and after,
how far the networks' pose and depth are from the geometry's on those frames, and the
network's agreement with its targets.
OUT holds savo infer's outputs, the training run (config.yaml, metrics.jsonl, tb/) and
the adapted checkpoint checkpoints/last.pt.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = EPILOG
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("--input", required=True, metavar="DIR|VIDEO", help="folder of images (natural name order) or a video file")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (a new one, or one without checkpoints/)")
    cam = parser.add_argument_group("intrinsics (required: training warps views with them), at the frames' own size")
    cam.add_argument("--calib", metavar="FILE", help="KITTI calib file (P2, else P0, or K; an optional D line of OpenCV distortion coefficients), an OpenCV / ROS camera YAML (with distortion_coefficients: frames are undistorted first) or 9 (K) / 12 (P) numbers")
    cam.add_argument("--fx", type=float, help="focal length in pixels")
    cam.add_argument("--fy", type=float, help="default: fx")
    cam.add_argument("--cx", type=float, help="default: (width-1)/2")
    cam.add_argument("--cy", type=float, help="default: (height-1)/2")
    parser.add_argument("--minutes", type=float, default=10.0, metavar="M", help="training time budget in minutes (default 10)")
    parser.add_argument(
        "--checkpoint", metavar="CKPT", help="weights to start from (default: the weights shipped with savo, savo.weights)"
    )
    parser.add_argument(
        "--camera-height", type=float, metavar="H",
        help="camera height above the ground in metres (KITTI: 1.65): metric depth and trajectory from the ground plane",
    )
    parser.add_argument("--max-steps", type=int, metavar="N", help="stop after N training steps even within the budget")
    parser.add_argument("--device", default="auto", help="auto (CUDA when available), cpu, cuda or cuda:N (default auto)")
    parser.add_argument("--seed", type=int, help="random seed (default: the checkpoint config's train.seed)")
    parser.add_argument(
        "overrides", nargs="*", metavar="key=value", help="config overrides on top of the checkpoint's, e.g. optim.lr=1e-4"
    )
    parser.add_argument("--save-npy", action="store_true", help="also write float32 depth maps as depth_npy/%%06d.npy")
    parser.add_argument("--no-colormap", action="store_true", help="do not write depth_color/%%06d.png")
    parser.add_argument("--no-plot", action="store_true", help="do not draw trajectory_top.png")
    parser.add_argument("--fps", type=float, help="frame rate for the TUM timestamps (default: the video's, 10 for folders)")
    parser.add_argument("--lstm-window", type=int, metavar="N", help="inference: reset the CodeLSTM state every N frames")
    parser.add_argument(
        "--no-geometry-targets", action="store_true",
        help="train with the paper's losses alone (default: also with the geometric stage's poses and triangulated "
        "depths of the video as confidence-weighted targets, loss.lambda_geo_*)",
    )
    parser.add_argument(
        "--pose", default="geometric", choices=["geometric", "network"],
        help="inference: where each step's pose comes from (see savo infer --help; default geometric)",
    )
    parser.add_argument(
        "--fast-flow", action="store_true",
        help="the geometric stage's preset flow for the training targets and the inference (1.7x faster a frame; "
        "default: its finest flow, as savo infer --fine-flow, which gives better targets and depth); the checks "
        "against the geometry use the preset flow either way, so their figures compare between runs",
    )


def run(args: argparse.Namespace) -> int:
    limit_openmp_spinning()
    from savo.infer.adapt import AdaptOptions, adapt_to_folder

    summary = adapt_to_folder(
        AdaptOptions(
            input=args.input,
            out=args.out,
            checkpoint=args.checkpoint,
            calib=args.calib,
            fx=args.fx,
            fy=args.fy,
            cx=args.cx,
            cy=args.cy,
            minutes=args.minutes,
            max_steps=args.max_steps,
            camera_height=args.camera_height,
            device=args.device,
            seed=args.seed,
            overrides=list(args.overrides),
            save_npy=args.save_npy,
            colormap=not args.no_colormap,
            plot=not args.no_plot,
            fps=args.fps,
            lstm_window=args.lstm_window,
            progress=not args.quiet,
            pose=args.pose,
            fine_flow=not args.fast_flow,
            geometry_targets=not args.no_geometry_targets,
        )
    )
    a = summary["adapt"]
    pho = a["photometric"]
    ground = summary.get("ground_plane")
    units = (
        f"m (camera height {ground['camera_height_m']:g} m, scale {ground['scale']:.4g})"
        if ground and ground.get("scale") is not None
        else "(model units)"
    )
    geo = a.get("geometry", {})
    before, after = (geo.get(k, {}).get("rotation_deg") for k in ("before", "after"))
    agreement = "" if before is None or after is None else (
        f", the network's rotation {before:.3f} -> {after:.3f} deg a step from the geometry's")
    print(
        f"adapted {a['steps']} steps in {a['train_seconds']:.0f} s on {a['device']}: photometric error "
        f"{pho['before']['error']:.4f} -> {pho['after']['error']:.4f} on {pho['measured_on']}{agreement}; "
        f"{summary['frames']} frames -> {args.out}, path length {summary['path_length']:.2f} {units}"
    )
    targets = a["geometry_targets"]
    fit = targets.get("agreement")
    if fit is not None:
        b, f = fit["before"], fit["after"]

        def show(key: str) -> str:
            return "n/a" if b[key] is None or f[key] is None else f"{b[key]:.3g} -> {f[key]:.3g}"

        print(f"geometric targets ({targets['confident_steps']} confident steps): on {fit['measured_on']}, the network "
              f"against its targets: depth |log| {show('depth_log_l1')}, rotation {show('rot_deg')} deg, "
              f"relative translation {show('trans')}")
    elif targets.get("reason"):
        print(f"geometric targets not used: {targets['reason']}")
    return 0
