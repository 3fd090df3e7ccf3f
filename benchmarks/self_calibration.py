"""Self-calibration on the real KITTI frames: the focal length (and principal point) that
:mod:`savo.geometry.self_calibration` finds in seq 07 (turns) and 06 (nearly straight), on
the frames as they are, cropped and resized, against the truth of ``calib.txt`` (P0).

Each case makes its frames at the native size (a crop of the 1226x370 frames, a resize), then
does what the engine's geometric stage does (:class:`savo.infer.engine.geometric_pose.GeometricPose`):
the grey frames at its geometry resolution (0.4 of native, at least 320 px wide), OpenCV DIS
``medium`` flows forward and backward of every consecutive pair, the Sobel gradient; then
:func:`savo.geometry.self_calibration.estimate_intrinsics`. The estimate is brought back to the
native size and printed beside the truth (the truth of a crop: the principal point moves by
the crop's corner; of a resize: ``fx' = fx * s``, ``cx' = (cx + 0.5) s - 0.5``).

The ``k1`` column is the division-model radial term fitted with the focal length (radius in
half widths; KITTI's frames are rectified: it should find none).

Timing: ms a frame of the estimate alone (the flows are the engine's, computed anyway; their
ms a frame are printed beside), on the CPU named; other jobs on the machine make them noisy.

With ``--speed``, each case's frames also go through ``savo infer`` with no intrinsics (the
warm-up reads them first, then the engine runs with the answer) and through the classical
pipeline of ``benchmarks/real_kitti_vo.py`` with the true K, one after the other: ms a frame
of the engine (median step), of the warm-up (its time over the run's frames) and of the
classical pipeline (median), and savo's (engine + warm-up) against the classical one: the
issue's bound is 0.7. ``--rounds N`` repeats the pair N times and prints the medians (the
ratio's median over the rounds): this machine's speed drifts between runs.

With ``--e2e``, each case also runs ``savo infer`` (the shipped weights, the default
geometric pose) twice over its frames (written as PNGs to a temporary folder): with the
estimated intrinsics (the prior where the estimate is not observed: what the engine would
use) and with the true ones, and prints the snippet RE and ATE (5-frame snippets, the protocol of
``benchmarks/real_kitti_vo.py``, whose ``evaluate`` it uses) of both; the ground-truth poses
are those of the uncropped sequence (a crop or a resize does not move the camera).

Usage::

    python benchmarks/self_calibration.py                  # the estimates
    python benchmarks/self_calibration.py --e2e            # and savo infer with them
    python benchmarks/self_calibration.py --speed --rounds 3 --cases 06 07   # the warm-up's cost against the classical pipeline
    python benchmarks/self_calibration.py --cases 07 07-crop70 --json out.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from savo.geometry import resize_intrinsics
from savo.geometry.self_calibration import SelfCalibrationSettings, estimate_intrinsics
from savo.infer.engine.geometric_pose import GeometricPose, pair_flows, texture_gradient
from savo.infer.engine.threads import one_blas_thread
from savo.io.kitti import intrinsics_from_calib
from savo.io.poses import read_trajectory

sys.path.insert(0, str(Path(__file__).resolve().parent))
from real_kitti_vo import classical_vo, data_root, evaluate  # noqa: E402
from real_video_speed import cpu_name  # noqa: E402

#: case name -> (sequence, crop (x0, x1, y0, y1) of the native frame or None, resize factor)
CASES = {
    "07": ("07", None, 1.0),
    "07-crop70": ("07", (184, 1042, 0, 370), 1.0),  # the central 0.7 of the width
    "07-half": ("07", None, 0.5),
    "07-left70-top300": ("07", (0, 858, 0, 300), 1.0),  # off-centre: the principal point 173 px right of the centre
    "07-right75-bottom330": ("07", (300, 1226, 40, 370), 1.0),  # off-centre the other way
    "06": ("06", None, 1.0),
    "06-crop70": ("06", (184, 1042, 0, 370), 1.0),
    "06-half": ("06", None, 0.5),
}


def case_frames(seq: str, crop, resize: float) -> tuple[list[np.ndarray], np.ndarray]:
    """(grey native frames of the case, their true K)."""
    seq_dir = data_root() / "sequences" / seq
    K = np.asarray(intrinsics_from_calib(seq_dir / "calib.txt", "image_0"), dtype=np.float64)
    frames = []
    for path in sorted((seq_dir / "image_0").glob("*.png")):
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if crop is not None:
            x0, x1, y0, y1 = crop
            img = np.ascontiguousarray(img[y0:y1, x0:x1])
        if resize != 1.0:
            img = cv2.resize(img, (round(img.shape[1] * resize), round(img.shape[0] * resize)), interpolation=cv2.INTER_AREA)
        frames.append(img)
    if crop is not None:
        K = K.copy()
        K[0, 2] -= crop[0]
        K[1, 2] -= crop[2]
    if resize != 1.0:
        h0, w0 = (crop[3] - crop[2], crop[1] - crop[0]) if crop is not None else (370, 1226)
        K = np.asarray(resize_intrinsics(K, (h0, w0), frames[0].shape))
    return frames, K


def estimate(frames: list[np.ndarray], settings: SelfCalibrationSettings):
    """(IntrinsicsEstimate at the geometry size, K at the native size, flow ms/frame, estimate ms/frame)."""
    native_hw = frames[0].shape
    gp = GeometricPose(np.eye(3), native_hw)  # only its geometry size and shrink are used
    small = [gp.shrink(f) for f in frames]
    gradients = [texture_gradient(s) for s in small]
    fw_dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    bw_dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    t0 = time.perf_counter()
    pairs = [pair_flows(fw_dis, bw_dis, a, b) for a, b in zip(small[:-1], small[1:])]  # as the warm-up's
    forward, backward = [f for f, _ in pairs], [b for _, b in pairs]
    t1 = time.perf_counter()
    with one_blas_thread():  # as savo infer's warm-up and savo calibrate run it
        est = estimate_intrinsics(forward, backward, gradients, settings)
    t2 = time.perf_counter()
    K_native = np.asarray(resize_intrinsics(est.K, gp.geometry_hw, native_hw))
    n = len(frames)
    return est, K_native, 1000.0 * (t1 - t0) / n, 1000.0 * (t2 - t1) / n


def snippet_errors(frames: list[np.ndarray], K: np.ndarray, seq: str, out: Path) -> tuple[float, float]:
    """(snippet RE in deg, snippet ATE in m) of savo infer (default geometric pose) over the frames with K."""
    from savo.infer.stream.options import InferOptions
    from savo.infer.stream.run import infer_to_folder

    images = write_pngs(frames, out / "images")
    run = out / "run"
    infer_to_folder(
        InferOptions(checkpoint=None, input=images, out=run, fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]),
                     cy=float(K[1, 2]), colormap=False, plot=False, progress=False)
    )
    traj = read_trajectory(run / "trajectory_kitti.txt").poses
    gt = read_trajectory(data_root() / "poses" / f"{seq}.txt").poses
    gt = np.linalg.inv(gt[0]) @ gt[: len(traj)]
    snippet = evaluate(gt, traj, False)["snippet"]
    return math.degrees(snippet["re_mean"]), snippet["ate_mean"]


def write_pngs(frames: list[np.ndarray], images: Path) -> Path:
    """The case's frames as the PNG folder both pipelines read."""
    images.mkdir(parents=True, exist_ok=True)
    for i, f in enumerate(frames):
        cv2.imwrite(str(images / f"{i:06d}.png"), f)
    return images


def speed(images: Path, K: np.ndarray, out: Path) -> dict:
    """ms a frame: savo infer with no intrinsics (engine median step, warm-up over the run's
    frames) and the classical pipeline with ``K`` (median), on the same PNGs (``images``)."""
    from savo.infer.stream.options import InferOptions
    from savo.infer.stream.run import infer_to_folder

    summary = infer_to_folder(InferOptions(checkpoint=None, input=images, out=out, colormap=False, plot=False,
                                           progress=False))
    rec = summary["intrinsics"]
    warm = rec["ms_per_frame"] * rec["frames_read"] / summary["frames"]
    engine = summary["ms_per_frame"]["total"]
    _, classical = classical_vo(sorted(images.glob("*.png")), K)
    return {"engine_ms": engine, "warm_up_ms": warm, "classical_ms": classical, "ratio": (engine + warm) / classical}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    p.add_argument("--e2e", action="store_true", help="also run savo infer with the estimate and with the truth")
    p.add_argument("--speed", action="store_true", help="also time savo infer with no intrinsics against the classical pipeline")
    p.add_argument("--rounds", type=int, default=1,
                   help="--speed: this many rounds of savo and the classical pipeline, one after the other; the medians")
    p.add_argument("--window", type=int, default=SelfCalibrationSettings.window)
    p.add_argument("--pp-min-offset", type=float, default=SelfCalibrationSettings.pp_min_offset,
                   help="the found principal point replaces the centre beyond this share of the width")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    if not data_root().is_dir():
        print(f"no KITTI odometry samples at {data_root()} (set SAVO_DATA)", file=sys.stderr)
        return 2
    settings = SelfCalibrationSettings(window=args.window, pp_min_offset=args.pp_min_offset)
    print(f"self-calibration, window {settings.window} frames every {settings.stride}; {cpu_name()}; "
          "one BLAS thread (savo.infer.engine.threads.one_blas_thread)")
    head = (f"{'case':<22} {'size':>9} {'fx true':>8} {'fx est':>8} {'err %':>7} {'cx t/e':>13} {'cy t/e':>13} "
            f"{'source':>9} {'sd':>6} {'win':>6} {'frames':>6} {'k1':>7} {'flow ms':>7} {'est ms':>7}")
    if args.e2e:
        head += f" {'RE est°':>8} {'RE true°':>8} {'goal°':>7} {'ATE est':>8} {'ATE true':>8}"
    if args.speed:
        head += f" {'engine':>7} {'warm-up':>7} {'classic':>7} {'ratio':>6}"
    print(head)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.cases:
            seq, crop, resize = CASES[name]
            frames, K_true = case_frames(seq, crop, resize)
            est, K, flow_ms, est_ms = estimate(frames, settings)
            h, w = frames[0].shape
            err = 100.0 * (K[0, 0] / K_true[0, 0] - 1.0)
            row = {
                "size": [w, h], "fx_true": K_true[0, 0], "fx": K[0, 0], "error_pct": err,
                "cx_true": K_true[0, 2], "cx": K[0, 2], "cy_true": K_true[1, 2], "cy": K[1, 2],
                "source": est.source, "principal_point": est.principal_point, "sd_log_f": est.sd_log_f,
                "windows": est.windows, "windows_tried": est.windows_tried, "frames": est.frames,
                "flow_ms_per_frame": flow_ms, "estimate_ms_per_frame": est_ms, "reason": est.reason,
                "distortion": est.distortion, "distortion_k1": est.distortion_k1, "distortion_sd": est.distortion_sd,
            }
            line = (f"{name:<22} {w:>4}x{h:<4} {K_true[0, 0]:>8.1f} {K[0, 0]:>8.1f} {err:>+7.2f} "
                    f"{K_true[0, 2]:>6.1f}/{K[0, 2]:<6.1f} {K_true[1, 2]:>6.1f}/{K[1, 2]:<6.1f} {est.source:>9} "
                    f"{est.sd_log_f:>6.3f} {est.windows:>2}/{est.windows_tried:<3} {est.frames:>6} {est.distortion_k1:>+7.3f} "
                    f"{flow_ms:>7.1f} {est_ms:>7.1f}")
            if args.e2e:
                row["re_estimate_deg"], row["ate_estimate_m"] = snippet_errors(frames, K, seq, Path(tmp) / f"{name}_est")
                row["re_true_deg"], row["ate_true_m"] = snippet_errors(frames, K_true, seq, Path(tmp) / f"{name}_true")
                goal = 1.5 * row["re_true_deg"] + 0.02
                line += (f" {row['re_estimate_deg']:>8.3f} {row['re_true_deg']:>8.3f} {goal:>7.3f}"
                         f" {row['ate_estimate_m']:>8.4f} {row['ate_true_m']:>8.4f}")
            if args.speed:
                images = write_pngs(frames, Path(tmp) / f"{name}_speed" / "images")
                rounds = [speed(images, K_true, Path(tmp) / f"{name}_speed" / f"run{i}") for i in range(max(1, args.rounds))]
                row["speed"] = sp = {k: float(np.median([r[k] for r in rounds])) for k in rounds[0]}
                row["speed_rounds"] = rounds
                line += f" {sp['engine_ms']:>7.1f} {sp['warm_up_ms']:>7.1f} {sp['classical_ms']:>7.1f} {sp['ratio']:>6.2f}"
            print(line + (f"  ({est.reason})" if est.reason else ""), flush=True)
            results[name] = row
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
