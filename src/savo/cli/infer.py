"""``savo infer``: run a checkpoint online over a video or an image folder (see :mod:`savo.infer.stream.run`)."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--checkpoint", metavar="CKPT", help="savo checkpoint (.pt); default: the weights shipped with savo (savo.weights)"
    )
    parser.add_argument(
        "--input", required=True, metavar="DIR|VIDEO|CAMERA|URL",
        help="folder of images (natural name order), a video file, a camera (0, /dev/video0) or a stream URL "
        "OpenCV's FFmpeg opens (rtsp://, http://, udp://, ...)",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (depth/, trajectories, summary.json)")
    cam = parser.add_argument_group(
        "intrinsics (optional: the networks do not use them; given, calib.txt at the native size is written)"
    )
    cam.add_argument("--calib", metavar="FILE", help="KITTI calib file (P2, else P0, or K; an optional D line of OpenCV distortion coefficients), an OpenCV / ROS camera YAML (with distortion_coefficients: frames are undistorted first) or 9 (K) / 12 (P) numbers")
    cam.add_argument("--fx", type=float, help="focal length in pixels at the native resolution")
    cam.add_argument("--fy", type=float, help="default: fx")
    cam.add_argument("--cx", type=float, help="default: (width-1)/2")
    cam.add_argument("--cy", type=float, help="default: (height-1)/2")
    parser.add_argument("--save-npy", action="store_true", help="also write float32 depth maps as depth_npy/%%06d.npy")
    parser.add_argument("--no-colormap", action="store_true", help="do not write depth_color/%%06d.png")
    parser.add_argument("--no-plot", action="store_true", help="do not draw trajectory_top.png")
    parser.add_argument("--max-frames", type=int, metavar="N", help="stop after N input frames (counted from the input's start)")
    parser.add_argument("--max-seconds", type=float, metavar="S", help="stop after S seconds (a live source)")
    parser.add_argument(
        "--read-timeout", type=float, default=10.0, metavar="S",
        help="a live source that sends no frame for S seconds has stalled: the run ends there (default 10)",
    )
    parser.add_argument(
        "--resume", action="store_true",
        help="continue the run stopped in --out (Ctrl-C, SIGTERM, a kill, --max-frames): the frames done are kept, "
        "the trajectory goes on from the last one",
    )
    parser.add_argument(
        "--keep-duplicates", action="store_true",
        help="process blank frames and frames that repeat the previous one (default: skipped and counted)",
    )
    parser.add_argument("--fps", type=float, help="frame rate for the TUM timestamps (default: the video's, 10 for folders)")
    parser.add_argument(
        "--scale", type=float, default=1.0,
        help="multiply depth and translations by this (monocular outputs are up to an unknown scale; default 1)",
    )
    parser.add_argument(
        "--camera-height", type=float, metavar="H",
        help="camera height above the ground in metres (KITTI: 1.65): depth and trajectory in metres, from the height "
        "of the road the two views triangulate (--pose network: the ground plane in the predicted depth); needs the "
        "intrinsics; the scale and fit quality go to summary.json",
    )
    parser.add_argument(
        "--pose", default="geometric", choices=["geometric", "network"],
        help="geometric (default): rotation and direction from the essential matrix of a dense flow, length from the "
        "learned depth, the network's pose where the geometry declines a frame (needs the intrinsics); "
        "network: the paper's PoseMaskNet pose for every frame",
    )
    parser.add_argument(
        "--no-depth-fusion", action="store_true",
        help="write the network's depth (resized to the input's size) instead of the depth fused with the geometric "
        "pose's triangulation (the default where the geometric pose runs)",
    )
    parser.add_argument(
        "--no-refinement", action="store_true",
        help="no keyframe refinement of the rotations (savo.infer.engine.refinement): trajectory_refined_kitti.txt "
        "then repeats the online trajectory",
    )
    parser.add_argument(
        "--fine-flow", action="store_true",
        help="the geometric pose's and depth's flows down to the finest level (and the step lengths leaning half as "
        "much on the learned depth): better depth, rotations and step lengths at about 1.7x the time a frame "
        "(for recorded video; the self-calibration keeps its own flows)",
    )
    parser.add_argument(
        "--lstm-window", type=int, metavar="N",
        help="reset the CodeLSTM state every N frames (default: carry it over the whole stream)",
    )
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default cpu)")
    parser.add_argument(
        "--precision", default="auto", choices=["auto", "fp32", "bf16"],
        help="auto (default): bf16 autocast + channels-last on a CPU with AMX/AVX512-BF16 or a bf16 GPU, fp32 elsewhere",
    )


def run(args: argparse.Namespace) -> int:
    from savo.infer.stream.options import InferOptions
    from savo.infer.stream.run import infer_to_folder

    summary = infer_to_folder(
        InferOptions(
            checkpoint=args.checkpoint,
            input=args.input,
            out=args.out,
            calib=args.calib,
            fx=args.fx,
            fy=args.fy,
            cx=args.cx,
            cy=args.cy,
            save_npy=args.save_npy,
            colormap=not args.no_colormap,
            plot=not args.no_plot,
            max_frames=args.max_frames,
            device=args.device,
            fps=args.fps,
            depth_scale=args.scale,
            lstm_window=args.lstm_window,
            progress=not args.quiet,
            camera_height=args.camera_height,
            precision=args.precision,
            pose=args.pose,
            fuse_depth=not args.no_depth_fusion,
            refine=not args.no_refinement,
            fine_flow=args.fine_flow,
            resume=args.resume,
            max_seconds=args.max_seconds,
            read_timeout=args.read_timeout,
            skip_duplicates=not args.keep_duplicates,
        )
    )
    ms = summary["ms_per_frame"]
    print(
        f"{summary['frames']} frames -> {args.out}{_stopped(summary)}: {ms.get('total', 0.0):.1f} ms/frame "
        f"(flow {ms['flow']:.1f}, encoder {ms['encoder']:.1f}, lstm {ms['lstm']:.1f}, depth {ms['depth']:.1f}, "
        f"pose {ms['pose']:.1f}, geometry {ms['geometry']:.1f} beside them), path length {summary['path_length']:.2f} "
        f"{_units(summary)}; poses: {_sources(summary)}"
    )
    return EXIT_CODES.get(summary.get("stopped"), 0)


#: Exit status of a run stopped by a signal (128 + the signal's number, as a shell reports it).
EXIT_CODES = {"SIGINT": 130, "SIGTERM": 143}


def _stopped(summary: dict) -> str:
    """`` (stopped by SIGINT; continue with --resume)`` and the skips, for the closing line."""
    parts = []
    if summary.get("stopped") in ("SIGINT", "SIGTERM", "max_seconds", "max_frames"):
        parts.append(f"stopped by {summary['stopped']}; continue with --resume")
    skipped = {k: v for k, v in summary.get("skipped", {}).items() if v}
    if skipped:
        parts.append("skipped " + ", ".join(f"{v} {k}" for k, v in skipped.items()))
    if summary.get("input_end") in ("truncated", "stalled", "closed"):
        parts.append(f"input {summary['input_end']}")
    return f" ({'; '.join(parts)})" if parts else ""


def _sources(summary: dict) -> str:
    """``geometric 158, stationary 2, fallback:low_inliers 1`` for the closing line."""
    counts = summary["pose"]["sources"]
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])) or "none"


def _units(summary: dict) -> str:
    """``(metres, ground plane scale x)`` or ``(model units)`` for the closing line."""
    ground = summary.get("ground_plane")
    if ground and ground.get("scale") is not None:
        return (
            f"m (camera height {ground['camera_height_m']:g} m: scale {ground['scale']:.4g}, ground found in "
            f"{ground['frames_fitted']}/{ground['frames']} frames)"
        )
    return "(model units)"
