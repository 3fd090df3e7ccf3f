"""``savo calibrate``: the camera's intrinsics from a video (or image folder) alone, written as
a KITTI-style calib file that ``savo infer --calib`` reads (see
:mod:`savo.infer.engine.self_calibration`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--input", required=True, metavar="DIR|VIDEO|CAMERA|URL",
                        help="folder of images (natural name order), a video file, a camera or a stream URL")
    parser.add_argument("--out", required=True, type=Path, metavar="FILE",
                        help="calib file to write (one line P2: fx 0 cx 0 0 fy cy 0 0 0 1 0, at the native size)")
    parser.add_argument("--max-frames", type=int, default=300, metavar="N",
                        help="read at most N frames (default 300; fewer where the estimate settles sooner)")
    parser.add_argument("--allow-prior", action="store_true",
                        help="write the prior (fx = 0.7 x width, principal point at the centre) where the video does not "
                        "show the focal length (default: an error, nothing written)")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the estimate's record (summary.json's intrinsics)")
    parser.add_argument("--check", metavar="CALIB",
                        help="a calib file (as savo infer --calib reads) to check against the video: a warning where its "
                        "focal length differs from the one the video shows by more than 10 %%")
    parser.add_argument("--fps", type=float, help=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    from savo.errors import ArgumentError, SavoError
    from savo.infer.engine.self_calibration import intrinsics_record
    from savo.infer.stream.calibration import calibrate_input
    from savo.infer.stream.writers import write_calib
    from savo.utils.atomic import atomic_write_text

    if args.max_frames < 3:
        raise ArgumentError(f"--max-frames must be at least 3, got {args.max_frames}")
    lens = None
    if args.check is not None:
        from savo.infer.stream.intrinsics import resolve_camera

        K_file, distortion = resolve_camera(args.check, None, None, None, None, (1, 1), check=False)
        lens = None if distortion is None else (K_file, distortion)  # the check sees the frames undistorted
    cal = calibrate_input(args.input, max_frames=args.max_frames, fps=args.fps, lens=lens)
    est = cal.estimate
    if args.check is not None:
        from savo.infer.stream.calibration import check_given_intrinsics

        given, _ = resolve_camera(args.check, None, None, None, None, cal.native_hw)
        if check_given_intrinsics(given, cal, args.check) is None and est.observed:
            print(f"{args.check}: fx {given[0, 0]:.1f} agrees with the video's {cal.K[0, 0]:.1f} (within 10 %)")
    record = intrinsics_record(cal.K, est.source, cal)
    if args.json is not None:
        atomic_write_text(args.json, json.dumps(record, indent=1) + "\n")
    if not est.observed and not args.allow_prior:
        raise SavoError(f"{args.input}: {est.reason}; nothing written (--allow-prior writes the prior)")
    write_calib(args.out, cal.K)
    K = cal.K
    what = (f"estimated from {est.windows} windows over {cal.frames} frames, +-{100 * est.sd_log_f:.1f} %"
            if est.observed else f"the prior: {est.reason}")
    point = {"horizontal": "cx estimated, cy at the centre", "centre": "at the centre"}.get(est.principal_point,
                                                                                          est.principal_point)
    print(f"fx = fy = {K[0, 0]:.2f}, cx = {K[0, 2]:.2f}, cy = {K[1, 2]:.2f} ({what}; principal point "
          f"{point}; lens distortion: {est.distortion}) -> {args.out}; {cal.ms_per_frame:.1f} ms/frame")
    return 0
