"""The evaluation commands end to end: eval-depth, eval-pose, export-gt-depth."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

from savo.cli.main import main
from savo.eval.velodyne import load_gt_depths, save_gt_depths
from savo.io.kitti import write_depth_png
from savo.io.poses import read_trajectory, write_kitti_poses

DEPTH_KEYS = {"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3", "n", "cap"}


def _depth_case(tmp_path):
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:60, 0:200]
    dense = [(5.0 + 60.0 * xx / 200 + 5.0 * yy / 60 + k).astype(np.float32) for k in range(3)]  # smooth scenes
    gt = [np.where(rng.random(d.shape) < 0.3, d, 0.0).astype(np.float32) for d in dense]  # sparse GT
    # disparity at half size, off by a scale (median scaling fixes it) and 5 % noise
    disp = np.stack([1.0 / (0.1 * d[::2, ::2]) for d in dense]) * rng.uniform(0.95, 1.05, (3, 30, 100))
    npz, npy = tmp_path / "gt.npz", tmp_path / "disp.npy"
    save_gt_depths(npz, gt)
    np.save(npy, disp.astype(np.float32))
    return npz, npy


def test_eval_depth_json_and_table(tmp_path, capsys):
    npz, npy = _depth_case(tmp_path)
    out = tmp_path / "m.json"
    assert main(["eval-depth", "--pred-npy", str(npy), "--gt-npz", str(npz), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    header = next(line for line in text.splitlines() if line.startswith("Cap"))
    assert header.split()[1:4] == ["Abs", "Rel", "Sq"] and "δ<1.25³" in header
    m = json.loads(out.read_text())
    assert set(m) == DEPTH_KEYS and m["n"] == 3 and m["cap"] == 80.0
    assert 0 < m["abs_rel"] < 0.5 and m["a3"] > 0.9
    assert main(["eval-depth", "--pred-npy", str(npy), "--gt-npz", str(npz), "--caps", "50", "80",
                 "--json", str(out)]) == 0
    both = json.loads(out.read_text())
    assert set(both) == {"50", "80"} and set(both["50"]) == DEPTH_KEYS and both["50"]["cap"] == 50.0
    assert both["80"]["abs_rel"] == pytest.approx(m["abs_rel"])


def test_eval_depth_on_dense_depth_pngs_defaults_to_no_crop(tmp_path):
    depth_dir = tmp_path / "sequences" / "00" / "depth"
    depth = np.full((20, 40), 10.0, dtype=np.float32)
    for i in range(2):
        write_depth_png(depth_dir / f"{i:06d}.png", depth)
    pred = np.full((2, 20, 40), 10.0, dtype=np.float32)
    pred[:, :5] = 30.0  # wrong only above Garg's crop
    npy = tmp_path / "depth.npy"
    np.save(npy, pred)
    out = tmp_path / "m.json"
    args = ["eval-depth", "--pred-npy", str(npy), "--pred-is-depth", "--gt-dir", str(depth_dir),
            "--no-median-scaling", "--json", str(out)]
    assert main(args) == 0
    assert json.loads(out.read_text())["abs_rel"] == pytest.approx(2.0 * 5 / 20)
    assert main(args + ["--garg-crop"]) == 0
    assert json.loads(out.read_text())["abs_rel"] == pytest.approx(0.0)


def test_eval_depth_user_errors(tmp_path, capsys):
    npz, npy = _depth_case(tmp_path)
    np.save(tmp_path / "two.npy", np.ones((2, 30, 100), dtype=np.float32))
    assert main(["eval-depth", "--pred-npy", str(tmp_path / "two.npy"), "--gt-npz", str(npz)]) == 2
    assert "2 predictions for 3" in capsys.readouterr().err
    assert main(["eval-depth", "--pred-npy", str(tmp_path / "nope.npy"), "--gt-npz", str(npz)]) == 2
    assert "nope.npy" in capsys.readouterr().err
    assert main(["eval-depth", "--gt-npz", str(npz)]) == 2
    assert "--pred-npy" in capsys.readouterr().err


def _real_poses(kitti_data, seq, n):
    return read_trajectory(kitti_data / "kitti_odometry" / "poses" / f"{seq}.txt").poses[:n]


def test_eval_pose_snippet_and_kitti_json_and_plots(kitti_data, tmp_path, capsys):
    gt_poses = _real_poses(kitti_data, "00", 1200)
    gt = tmp_path / "00.txt"
    write_kitti_poses(gt, gt_poses)
    pred_poses = gt_poses.copy()
    pred_poses[:, :3, 3] *= 0.5  # monocular: wrong scale
    pred_poses[:, :3, 3] += np.random.default_rng(0).normal(0, 0.02, (1200, 3))
    pred = tmp_path / "pred.txt"
    write_kitti_poses(pred, pred_poses)
    out = tmp_path / "snip.json"
    assert main(["eval-pose", "--gt", str(gt), "--pred", str(pred), "--protocol", "snippet", "--json", str(out)]) == 0
    snip = json.loads(out.read_text())
    assert set(snip) == {"ate_mean", "ate_std", "re_mean", "re_std", "re_mean_deg", "re_std_deg", "n", "motion"}
    assert snip["n"] == 1196 and snip["re_mean_deg"] == pytest.approx(math.degrees(snip["re_mean"]))
    # Only the translation is perturbed: the turns are exactly those of the ground truth.
    assert snip["motion"]["yaw_gain"] == pytest.approx(1.0) and snip["motion"]["rotation_error_deg"] == pytest.approx(0.0)
    assert 0 < snip["ate_mean"] < 0.05
    out = tmp_path / "kitti.json"
    plots = tmp_path / "plots"
    assert main(["eval-pose", "--gt", str(gt), "--pred", str(pred), "--align", "scale", "--json", str(out),
                 "--plot", str(plots)]) == 0
    k = json.loads(out.read_text())
    assert set(k) == {"t_err", "r_err", "ate", "rpe_trans", "rpe_rot", "motion"}
    # The expected errors. Scaled by 2 onto the ground truth, each position carries noise of
    # 0.04 m an axis; a relative motion's error is the difference of two such, 0.04 sqrt(2)
    # an axis, whose length has the mean 2 sqrt(2 / pi) x that = 0.0903 m (a 3-D normal's
    # norm) at any frame distance. The rotations are exact.
    step_error = 2 * math.sqrt(2 / math.pi) * 0.04 * math.sqrt(2)
    assert k["rpe_trans"] == pytest.approx(step_error, rel=0.05)  # 1199 pairs: about 1 % spread
    # (to the rounding of arccos near 1, about 1e-8 degrees)
    assert k["r_err"] == pytest.approx(0.0, abs=1e-6) and k["rpe_rot"] == pytest.approx(0.0, abs=1e-6)
    # t_err is that error over the segment's length, averaged over the devkit's segments of
    # 100..800 m; on a drive of length D there are about (D - L) of length L (a start every
    # 10 frames), so the mean of 1 / L is sum((D - L) / L) / sum(D - L): 0.0046 / m on the
    # 880 m of these frames, t_err 0.042 %. Bound: 15 % either side (the segments share
    # frames and the count (D - L) is approximate; seeds 0-3 give 0.039 - 0.041 %).
    path = np.linalg.norm(np.diff(gt_poses[:, :3, 3], axis=0), axis=1).sum()
    lengths = np.arange(100.0, 900.0, 100.0)
    inverse_length = np.sum((path - lengths) / lengths) / np.sum(path - lengths)
    assert k["t_err"] == pytest.approx(100 * step_error * inverse_length, rel=0.15), (k["t_err"], path)
    assert k["motion"] == snip["motion"]  # one decomposition whatever the protocol
    assert {p.name for p in plots.iterdir()} == {"trajectory.png", "t_err_vs_length.png", "r_err_vs_length.png"}
    assert "t_err (%)" in capsys.readouterr().out
    # without alignment the halved scale shows: 50 % of each segment's chord, which on the
    # curves of seq 00 is shorter than the segment's length
    assert main(["eval-pose", "--gt", str(gt), "--pred", str(pred), "--align", "none", "--json", str(out)]) == 0
    assert 25 < json.loads(out.read_text())["t_err"] <= 50.5


def test_eval_pose_user_errors(tmp_path, capsys):
    gt = tmp_path / "gt.txt"
    write_kitti_poses(gt, np.tile(np.eye(4), (20, 1, 1)))
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3\n")
    assert main(["eval-pose", "--gt", str(gt), "--pred", str(bad)]) == 2
    assert "bad.txt" in capsys.readouterr().err
    assert main(["eval-pose", "--gt", str(gt), "--pred", str(gt), "--protocol", "snippet", "--align", "7dof"]) == 2
    assert "snippet" in capsys.readouterr().err


def test_export_gt_depth_command(kitti_data, tmp_path, capsys):
    raw = tmp_path / "raw"
    date = raw / "2011_09_26"
    scans = date / "2011_09_26_drive_0002_sync" / "velodyne_points" / "data"
    scans.mkdir(parents=True)
    for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt"):
        shutil.copy(kitti_data / "kitti_raw_calib" / "2011_09_26" / name, date / name)
    for i, frame in enumerate((69, 54)):
        shutil.copy(kitti_data / "kitti_object" / "training" / "velodyne" / f"00000{i}.bin", scans / f"{frame:010d}.bin")
    split = tmp_path / "split.txt"
    split.write_text("2011_09_26/2011_09_26_drive_0002_sync 0000000069 l\n"
                     "2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000054.png\n")
    out = tmp_path / "gt_depths.npz"
    assert main(["export-gt-depth", "--kitti-raw", str(raw), "--split-file", str(split), "--out", str(out),
                 "--no-progress"]) == 0
    maps = load_gt_depths(out)
    assert len(maps) == 2 and all(m.shape == (375, 1242) and (m > 0).sum() > 15_000 for m in maps)
    assert "wrote 2 depth maps" in capsys.readouterr().out
    # the full Eigen split names the first missing scans
    assert main(["export-gt-depth", "--kitti-raw", str(raw), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "missing" in err and "2011_09_26_drive_0002_sync/velodyne_points/data/0000000042.bin" in err


def test_eval_pose_draws_and_scores_savo_infers_refined_trajectory_beside_the_online_one(tmp_path, capsys):
    """A --pred named trajectory_kitti.txt with savo infer's trajectory_refined_kitti.txt
    beside it: the refined one is scored too (here it is the ground truth itself: r_err 0)
    and drawn in the same top view; without the file nothing more is printed."""
    from savo.geometry.keyframes import so3_exp

    step = np.eye(4)
    step[:3, :3] = so3_exp([0.0, np.radians(0.2), 0.0])
    step[2, 3] = 1.0
    gt_poses = [np.eye(4)]
    for _ in range(299):
        gt_poses.append(gt_poses[-1] @ step)
    gt_poses = np.stack(gt_poses)
    drift = step.copy()
    drift[:3, :3] = drift[:3, :3] @ so3_exp([np.radians(0.01), 0.0, 0.0])
    pred_poses = [np.eye(4)]
    for _ in range(299):
        pred_poses.append(pred_poses[-1] @ drift)
    gt, run = tmp_path / "gt.txt", tmp_path / "run"
    run.mkdir()
    write_kitti_poses(gt, gt_poses)
    write_kitti_poses(run / "trajectory_kitti.txt", np.stack(pred_poses))
    plots = tmp_path / "plots"
    assert main(["eval-pose", "--gt", str(gt), "--pred", str(run / "trajectory_kitti.txt"), "--align", "none"]) == 0
    assert "refined" not in capsys.readouterr().out
    write_kitti_poses(run / "trajectory_refined_kitti.txt", gt_poses)
    assert main(["eval-pose", "--gt", str(gt), "--pred", str(run / "trajectory_kitti.txt"), "--align", "none",
                 "--plot", str(plots)]) == 0
    out = capsys.readouterr().out
    assert "trajectory_refined_kitti.txt: t_err 0.000 %, r_err 0.000 deg/100m" in out, out
    assert (plots / "trajectory.png").is_file()
