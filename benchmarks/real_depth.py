"""Depth on real video: savo's depth maps against SGBM stereo depth of KITTI seq 06.

**The ground truth is a pseudo ground truth**: OpenCV semi-global block matching
(``cv2.StereoSGBM``) of the stereo pair ``image_0`` / ``image_1`` of the same frames, not
LiDAR. Its errors (thin structures, reflections, occlusion borders, the far range where one
disparity pixel is metres) are part of every row's figure; the rows are comparable with each
other, not with KITTI's LiDAR benchmark.

Protocol (issue 45, item 4):

- SGBM with ``numDisparities`` = :data:`NUM_DISPARITIES`, block 5, ``P1 = 8 * 5^2``,
  ``P2 = 32 * 5^2``, uniqueness 10, speckle filter; the right image's disparity is SGBM of the
  mirrored pair, and a left pixel is kept where the right disparity at its match is within
  :data:`LR_CHECK_PX` (1 px) of its own (left-right consistency);
- ``depth = fx * baseline / disparity`` with ``fx`` of ``P0`` and ``baseline = -P1[0, 3] / fx``
  (0.537 m) from ``calib.txt``;
- kept: 1 m < depth < 50 m, rows below 40 % of the image height, columns right of the
  disparity search range (``u >= NUM_DISPARITIES``: left of it the right camera does not see
  the match);
- every prediction is resized **bilinearly** to the native size (``cv2.resize``,
  ``INTER_LINEAR``; the network's maps are 64x192), then evaluated by
  :func:`savo.eval.depth_metrics.evaluate_depth` (no Garg crop, cap 50 m, the prediction
  clamped to [1, 50] m): **median-scaled** (per image ``median(gt) / median(pred)``) and
  **as written** (the map's own values, metres where the run had ``--camera-height``);
  metrics averaged over the images.

Rows:

- **constant depth**: one value for every pixel (median-scaled only: a constant has no units);
- **flat-road prior**: the road plane 1.65 m (KITTI's camera height) below the camera, level
  with it: ``z = fy * 1.65 / (v - cy)`` for rows below the principal point, and
  :data:`FAR_M` (50 m, the cap) for rows where that is farther (the horizon, the sky and
  everything standing above the road); metric by construction;
- **each ``--run NAME=DIR``**: the ``depth_npy/*.npy`` maps of a ``savo infer --save-npy``
  output folder (any: the shipped network, after ``savo adapt``, ...); ``--infer`` runs
  ``savo infer --calib --camera-height 1.65 --save-npy`` (shipped weights) on the frames
  first, twice: with ``--no-depth-fusion`` (the network's 64x192 maps resized bilinearly,
  times the stream's metric factor) and by default (the fused maps of the depth stage);
- **``--fuse``**: the geometry fusion of :mod:`savo.geometry.depth_fusion` run offline on
  the first run folder (with ``--infer``: the ``--no-depth-fusion`` one): DIS flows at the geometric stage's resolution and preset (as
  :meth:`savo.infer.engine.geometric_pose.GeometricPose.observe` computes them: 490x148 for KITTI),
  the run's metric trajectory and its depth maps; two reference rows (the learned map times
  its frame's scale from the triangulated points; the switch: triangulated depth where
  trusted, the scaled learned depth elsewhere), then each variant of :data:`VARIANTS`, with
  the depth stage's ms a frame (flows excluded: the geometric stage computes them; the
  resize to the native size included; the best of :data:`TIMING_PASSES` passes' medians).

Columns: the metrics median-scaled and as written; ``std log scale``: the standard deviation
over the frames of ``log(median(gt) / median(pred))``, how much a map's own scale wanders
from frame to frame (what median scaling hides and a metric map must not have).

Usage::

    python benchmarks/real_depth.py --infer --fuse          # everything on seq 06
    python benchmarks/real_depth.py --run shipped=runs/06 --run adapted=runs/06_adapt
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from savo.eval.depth_metrics import evaluate_depth
from savo.geometry import resize_intrinsics

REPO = Path(__file__).resolve().parents[1]
#: SGBM's disparity search range (pixels); also the left band without ground truth.
NUM_DISPARITIES = 128
#: Left-right consistency bound of the stereo ground truth (pixels).
LR_CHECK_PX = 1.0
MIN_DEPTH_M, MAX_DEPTH_M = 1.0, 50.0
#: Ground truth only below this fraction of the image height.
TOP_FRACTION = 0.40
#: The flat-road prior's depth above the horizon and beyond (metres: the cap).
FAR_M = 50.0
CAMERA_HEIGHT_M = 1.65


def data_root() -> Path:
    return Path(os.environ.get("SAVO_DATA", REPO.parent / "shared" / "data")) / "kitti_odometry"


def read_calib(path: Path) -> tuple[np.ndarray, float]:
    """(3, 3) K of P0 and the stereo baseline (m) from a KITTI ``calib.txt``."""
    rows = {}
    for line in path.read_text().splitlines():
        if ":" in line:
            key, values = line.split(":", 1)
            rows[key.strip()] = np.array([float(x) for x in values.split()])
    if "P0" not in rows or "P1" not in rows:
        raise SystemExit(f"{path}: needs P0 and P1 (stereo) for the SGBM ground truth")
    P0, P1 = rows["P0"].reshape(3, 4), rows["P1"].reshape(3, 4)
    return P0[:3, :3].copy(), float(-P1[0, 3] / P1[0, 0])


def _sgbm() -> cv2.StereoSGBM:
    block = 5
    return cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=NUM_DISPARITIES, blockSize=block, P1=8 * block**2, P2=32 * block**2,
        disp12MaxDiff=-1, uniquenessRatio=10, speckleWindowSize=100, speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM,
    )


def sgbm_depth(left: np.ndarray, right: np.ndarray, fx: float, baseline: float) -> np.ndarray:
    """(H, W) float64 pseudo ground-truth depth (m) of a rectified grey pair, 0 where not kept."""
    sgbm = _sgbm()
    d_left = sgbm.compute(left, right).astype(np.float32) / 16.0
    # The right image's disparity: SGBM of the mirrored pair (right as the left image).
    d_right = np.fliplr(sgbm.compute(np.ascontiguousarray(np.fliplr(right)), np.ascontiguousarray(np.fliplr(left)))).astype(np.float32) / 16.0
    h, w = left.shape
    v, u = np.mgrid[0:h, 0:w]
    u_match = np.rint(u - d_left).astype(np.int64)
    inside = (d_left > 0) & (u_match >= 0)
    back = np.zeros_like(d_left)
    back[inside] = d_right[v[inside], u_match[inside]]
    ok = inside & (back > 0) & (np.abs(back - d_left) <= LR_CHECK_PX)
    ok &= (v >= TOP_FRACTION * h) & (u >= NUM_DISPARITIES)
    depth = np.zeros((h, w), dtype=np.float64)
    depth[ok] = fx * baseline / d_left[ok]
    depth[(depth <= MIN_DEPTH_M) | (depth >= MAX_DEPTH_M)] = 0.0
    return depth


def flat_road_prior(hw: tuple[int, int], K: np.ndarray, height: float = CAMERA_HEIGHT_M, far: float = FAR_M) -> np.ndarray:
    """(H, W) depth of a level road ``height`` below the camera, ``far`` at and above the horizon."""
    h, w = hw
    below = np.arange(h, dtype=np.float64) - K[1, 2]
    with np.errstate(divide="ignore"):
        z = np.where(below > 0, K[1, 1] * height / below, np.inf)
    return np.repeat(np.minimum(z, far)[:, None], w, axis=1)


def read_run(run: Path, n: int) -> list[np.ndarray]:
    """The first ``n`` depth maps of a ``savo infer --save-npy`` folder."""
    files = sorted((run / "depth_npy").glob("*.npy"))
    if len(files) < n:
        raise SystemExit(f"{run}: {len(files)} depth_npy maps for {n} frames (run savo infer with --save-npy)")
    return [np.load(f).astype(np.float32) for f in files[:n]]


def evaluate(gts: list[np.ndarray], preds: list[np.ndarray], *, metric: bool = True) -> dict:
    """Median-scaled and as-written metrics of ``preds`` (any size: resized bilinearly)."""
    out = {"median": evaluate_depth(gts, preds, MIN_DEPTH_M, MAX_DEPTH_M, garg_crop=False, median_scaling=True, pred_is_depth=True,
                                    return_per_image=True)}
    out["scale_spread"] = float(np.std(np.log(out["median"].pop("ratios"))))
    out["median"].pop("per_image")
    if metric:
        out["written"] = evaluate_depth(gts, preds, MIN_DEPTH_M, MAX_DEPTH_M, garg_crop=False, median_scaling=False, pred_is_depth=True)
    return out


def run_infer(images: Path, calib: Path, out: Path, *extra: str) -> Path:
    cmd = [sys.executable, "-m", "savo", "infer", "--input", str(images), "--calib", str(calib), "--camera-height",
           str(CAMERA_HEIGHT_M), "--save-npy", "--no-colormap", "--out", str(out), *extra]
    print("$", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return out


def geometry_flows(left_files: list[Path], K: np.ndarray):
    """The geometric stage's flows of each pair, as the engine hands them to its depth stage
    (:attr:`TwoViewObservation.flows`: DIS ``F(t-1, t)`` and ``F(t, t-1)`` at its
    resolution); its intrinsics and size."""
    from savo.infer.engine.geometric_pose import GeometricPose

    native = cv2.imread(str(left_files[0]), cv2.IMREAD_GRAYSCALE)
    gp = GeometricPose(K, native.shape)
    fwd, bwd = [None], [None]
    for f in left_files:
        obs = gp.observe(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE))
        if obs is not None:
            fwd.append(obs.flows[0])
            bwd.append(obs.flows[1])
    return fwd, bwd, gp.K, gp.geometry_hw


#: The fusion variants (row name: settings changes, whether measurements carry over); the
#: last is savo.geometry.depth_fusion's default.
VARIANTS = {
    "fused: spread only (no road plane, no carry-over)": ({"plane_sigma": float("inf")}, False),
    "fused: + road plane": ({}, False),
    "fused: + carried measurements (default)": ({}, True),
}
#: Passes over the frames per variant: the ms reported is the best pass's median (the machine
#: is shared; the best pass is the least disturbed).
TIMING_PASSES = 3


def _fuse_pass(learned_maps, poses, fwd, bwd, Kg, native_hw, settings, carry):
    """(native-size maps, median ms a frame) of one pass of :func:`fuse_frame` over the frames."""
    from savo.geometry import depth_fusion as dfu

    maps, times, prev, last_scale = [], [], None, None
    for t in range(len(learned_maps)):
        t0 = time.perf_counter()
        if t == 0:  # no earlier frame: no pose, no flow
            zero = np.zeros((*fwd[1].shape[:2], 2), np.float32)
            res = dfu.fuse_frame(learned_maps[0], zero, zero, Kg, None, settings=settings)
        else:
            T = np.linalg.inv(poses[t - 1]) @ poses[t]
            res = dfu.fuse_frame(learned_maps[t], bwd[t], fwd[t], Kg, T, previous=prev if carry else None,
                                 fallback_scale=last_scale, settings=settings)
        maps.append(dfu.resize_depth(res.depth, native_hw))
        times.append(1000 * (time.perf_counter() - t0))
        prev = res
        last_scale = res.scale if res.scale_source == "frame" else last_scale
    return maps, float(np.median(times[1:]))


def fuse_variants(run: Path, left_files: list[Path], K: np.ndarray) -> dict[str, tuple[list[np.ndarray], float | None]]:
    """The fusion variants on a run folder: {row name: (native-size maps, ms a frame)}.

    The run's learned maps (``depth_npy``) and metric trajectory (``trajectory_kitti.txt``)
    with the flows of :func:`geometry_flows`; the ms are the depth stage's alone (the flows
    are the geometric stage's), the resize to the native size included. Two reference rows
    come first: the learned map times its frame's scale, and the switch (triangulated where
    trusted, the scaled learned depth elsewhere)."""
    import dataclasses

    from savo.geometry import depth_fusion as dfu
    from savo.io.poses import read_trajectory

    n = len(left_files)
    learned_maps = read_run(run, n)
    poses = read_trajectory(run / "trajectory_kitti.txt").poses
    fwd, bwd, Kg, ghw = geometry_flows(left_files, K)
    native_hw = cv2.imread(str(left_files[0]), cv2.IMREAD_GRAYSCALE).shape
    base = dfu.FusionSettings()
    scaled, switch = [learned_maps[0]], [learned_maps[0]]
    for t in range(1, n):
        res = dfu.fuse_frame(learned_maps[t], bwd[t], fwd[t], Kg, np.linalg.inv(poses[t - 1]) @ poses[t], settings=base)
        lp = dfu.resize_depth(learned_maps[t], res.depth.shape) * np.float32(res.scale)
        tri = dfu.triangulate_flow(*(cv2.resize(f, lp.shape[::-1], interpolation=cv2.INTER_AREA) * np.float32(lp.shape[1] / f.shape[1])
                                     for f in (bwd[t], fwd[t])), np.asarray(resize_intrinsics(Kg, ghw, lp.shape)),
                                   np.linalg.inv(poses[t - 1]) @ poses[t])
        sigma = dfu.triangulation_confidence(tri, base.scaled(lp.shape[1] / ghw[1]))
        scaled.append(dfu.resize_depth(lp, native_hw))
        switch.append(dfu.resize_depth(np.where(np.isfinite(sigma), tri.depth, lp), native_hw))
    rows: dict[str, tuple[list[np.ndarray], float | None]] = {
        "per-frame scale only (learned x its frame's scale)": (scaled, None),
        "switch: triangulated where trusted, else scaled learned": (switch, None),
    }
    for name, (changes, carry) in VARIANTS.items():
        st = dataclasses.replace(base, **changes)
        passes = [_fuse_pass(learned_maps, poses, fwd, bwd, Kg, native_hw, st, carry) for _ in range(TIMING_PASSES)]
        rows[name] = (passes[0][0], min(ms for _, ms in passes))
    return rows


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()}, {os.cpu_count()} cores"
    except OSError:
        pass
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"


def _fmt(v, spec: str = ".3f") -> str:
    return "—" if v is None else format(v, spec)


def print_table(rows: dict[str, dict], n: int, hw: tuple[int, int]) -> None:
    print(f"\nSeq 06, {n} frames {hw[0]}x{hw[1]}, SGBM stereo **pseudo** ground truth (1-50 m, rows below "
          f"{TOP_FRACTION:.0%}, LR check {LR_CHECK_PX:g} px, columns >= {NUM_DISPARITIES}); maps resized bilinearly "
          f"to the native size unless the row says otherwise; CPU: {cpu_name()}\n")
    print("| depth | abs_rel med. | sq_rel med. | rmse med. (m) | δ<1.25 med. | abs_rel written | rmse written (m) | δ<1.25 written | "
          "std log scale | ms/frame |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, r in rows.items():
        m, wr = r["median"], r.get("written")
        print(f"| {name} | {m['abs_rel']:.3f} | {m['sq_rel']:.3f} | {m['rmse']:.2f} | {m['a1']:.3f} | "
              f"{_fmt(wr and wr['abs_rel'])} | {_fmt(wr and wr['rmse'], '.2f')} | {_fmt(wr and wr['a1'])} | "
              f"{r['scale_spread']:.3f} | {_fmt(r.get('ms'), '.1f')} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seq", default="06", help="a sequence of ../shared/data with image_0, image_1, calib.txt (P0, P1)")
    ap.add_argument("--run", action="append", default=[], metavar="NAME=DIR", help="a savo infer --save-npy output folder")
    ap.add_argument("--infer", action="store_true", help="run savo infer (shipped weights) on the frames first")
    ap.add_argument("--fuse", action="store_true", help="the geometry fusion variants on the first run")
    ap.add_argument("--out", type=Path, default=None, help="where --infer writes (a temporary folder by default)")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = ap.parse_args(argv)

    seq = data_root() / "sequences" / args.seq
    if not (seq / "image_1").is_dir():
        raise SystemExit(f"{seq}: no image_1 (stereo) folder: the ground truth needs both cameras (set SAVO_DATA)")
    left_files = sorted((seq / "image_0").glob("*.png"))
    K, baseline = read_calib(seq / "calib.txt")
    t0 = time.perf_counter()
    gts = []
    for f in left_files:
        left = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        right = cv2.imread(str(seq / "image_1" / f.name), cv2.IMREAD_GRAYSCALE)
        gts.append(sgbm_depth(left, right, K[0, 0], baseline))
    n, hw = len(gts), gts[0].shape
    cover = np.mean([np.mean(g > 0) for g in gts])
    print(f"SGBM pseudo ground truth of {n} frames in {time.perf_counter() - t0:.1f} s: {cover:.1%} of the pixels kept "
          f"(baseline {baseline:.3f} m, fx {K[0, 0]:.1f})", flush=True)

    runs: list[tuple[str, Path]] = []
    for spec in args.run:
        name, _, d = spec.partition("=")
        runs.append((name, Path(d)) if d else (Path(name).name, Path(name)))
    tmp = None
    if args.infer:
        out = args.out or Path(tmp := tempfile.mkdtemp(prefix="savo_real_depth_")) / args.seq
        images, calib = seq / "image_0", seq / "calib.txt"
        runs[:0] = [("the network alone (savo infer --no-depth-fusion)", run_infer(images, calib, out / "network", "--no-depth-fusion")),
                    ("savo infer (default: fused)", run_infer(images, calib, out / "fused"))]

    rows: dict[str, dict] = {}
    rows["constant depth"] = evaluate(gts, [np.ones((8, 8), np.float32)] * n, metric=False)
    rows[f"flat-road prior ({CAMERA_HEIGHT_M} m, {FAR_M:g} m above the horizon)"] = evaluate(gts, [flat_road_prior(hw, K)] * n)
    for name, d in runs:
        rows[name] = evaluate(gts, read_run(d, n))
    if args.fuse:
        if not runs:
            raise SystemExit("--fuse needs a run (--infer or --run)")
        for name, (maps, ms) in fuse_variants(runs[0][1], left_files, K).items():
            rows[name] = evaluate(gts, maps)
            rows[name]["ms"] = ms
    print_table(rows, n, hw)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"seq": args.seq, "frames": n, "cpu": cpu_name(), "rows": rows}, indent=1))
    if tmp:
        print(f"(savo infer output left in {tmp})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
