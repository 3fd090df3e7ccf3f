"""End-to-end ``savo demo`` on a tiny world: every phase runs, every file is written, the
numbers are complete and finite, baselines see the same frames, the verdict matches."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from savo.demo import report as REPORT
from savo.demo.pipeline import METHODS, DemoOptions, DemoWorld, run_demo
from savo.demo.report import MIN_RELATIVE_GAIN

TINY = [
    "model.encoder_channels=[8,8,16,16,16,16]",
    "model.code_dim=16",
    "model.lstm_hidden=16",
    "data.height=64",
    "data.width=192",
    "data.seq_len=5",
    "data.num_workers=0",
    "loss.tc_spans=[2,4]",
    "train.val_every=2",
    "train.val_batches=1",
    "train.image_every=2",
]
FRAMES = 120
STEPS = 4
DEPTH_KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
SNIPPET_KEYS = ("ate_mean", "ate_std", "re_mean", "re_std", "n")
KITTI_KEYS = ("t_err", "r_err", "ate", "rpe_trans", "rpe_rot")


def _seed_with_long_test_drives(frames: int) -> int:
    """A world seed whose test sequences (02, 03 of four) drive over 100 m, so that the
    KITTI devkit's 100 m segments exist and t_err / r_err are numbers."""
    from savo.synth import make_sequence

    for seed in range(40):
        lengths = [
            np.linalg.norm(np.diff(make_sequence(seed, i, frames).poses[:, :3, 3], axis=0), axis=1).sum() for i in (2, 3)
        ]
        if min(lengths) > 105.0:
            return seed
    pytest.fail(f"no seed below 40 gives two test drives over 105 m in {frames} frames")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    import torch

    out = tmp_path_factory.mktemp("demo") / "out"
    seed = _seed_with_long_test_drives(FRAMES)
    # One thread: on a CPU shared with other jobs, spinning OpenMP threads make these tiny
    # networks many times slower (savo demo's CLI bounds the spinning instead,
    # savo.cli.limit_openmp_spinning, which must happen before torch loads).
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        result = run_demo(
            DemoOptions(
                out=out,
                minutes=5,
                seed=seed,
                device="cpu",
                overrides=TINY,
                world=DemoWorld(sequences=4, frames=FRAMES),
                max_steps=STEPS,
                progress=False,
                depth_examples=2,
            )
        )
    finally:
        torch.set_num_threads(threads)
    return result


def test_every_output_file_is_written(demo):
    out = demo.out
    report = json.loads((out / "report.json").read_text())
    tests = report["info"]["test_sequences"]
    assert tests == ["02", "03"] and report["info"]["train_sequences"] == ["00"] and report["info"]["val_sequence"] == "01"
    expected = ["report.md", "report.json", "depth_examples.png", "training_curve.png", "untrained.pt", "config.yaml"]
    expected += [f"trajectory_{s}.png" for s in tests]
    methods = ("trained", "trained_geometric", "untrained", "zero_motion", "constant_velocity")
    expected += [f"trajectories/{m}_{s}.txt" for s in tests for m in methods]
    expected += ["train/checkpoints/last.pt", "train/metrics.jsonl", "train/config.yaml"]
    for name in expected:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert list((out / "train" / "tb").glob("events.out.tfevents.*")), "no TensorBoard events"
    for fig in report["info"]["figures"].values():
        assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"]({fig})" in (out / "report.md").read_text()


def test_checkpoints_are_the_initial_and_the_trained_weights(demo):
    import torch

    from savo.train.checkpoint import load_checkpoint, load_model

    untrained = load_checkpoint(demo.out / "untrained.pt")
    trained = load_checkpoint(demo.out / "train" / "checkpoints" / "last.pt")
    assert untrained["step"] == 0 and trained["step"] == STEPS == demo.report["info"]["train_steps"]
    assert any(not torch.equal(untrained["model"][k], trained["model"][k]) for k in trained["model"])
    # The evaluated checkpoint: the last one (the demo's budget ends while the model still improves).
    info = demo.report["info"]
    assert info["checkpoint"] == "train/checkpoints/last.pt" and info["checkpoint_step"] == STEPS
    assert info["checkpoint_selected_by"] == "last step"
    assert load_checkpoint(demo.out / info["checkpoint"])["step"] == info["checkpoint_step"]
    model, cfg = load_model(demo.out / "train" / "checkpoints" / "last.pt")
    assert (cfg.data.height, cfg.data.width) == (64, 192)
    assert cfg.data.train_sequences == ["00"] and cfg.data.val_sequences == ["01"]  # never the test sequences


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def test_report_json_has_every_metric_as_a_finite_number(demo):
    report = json.loads((demo.out / "report.json").read_text())
    tests = report["info"]["test_sequences"]
    assert all(report["info"]["test_path_length_m"][s] > 100 for s in tests)
    for method in METHODS:
        entry = report[method]
        has_depth = method in ("trained", "untrained", "train_mean_depth")
        has_pose = method in ("trained", "trained_geometric", "untrained", "zero_motion", "constant_velocity")
        assert ("depth" in entry) == has_depth and ("pose" in entry) == has_pose, method
        if has_depth:
            assert sorted(entry["depth"]) == ["50", "80"]
            for cap, m in entry["depth"].items():
                assert all(_finite(m[k]) for k in DEPTH_KEYS), (method, cap, m)
                assert m["cap"] == float(cap)
        if has_pose:
            assert sorted(entry["pose"]) == tests
            for seq, m in entry["pose"].items():
                assert all(_finite(m["snippet"][k]) for k in SNIPPET_KEYS), (method, seq, m)
                assert all(_finite(m["kitti"][k]) for k in KITTI_KEYS), (method, seq, m)


def test_baselines_are_measured_on_the_same_frames(demo):
    r = demo.report
    frames = sum(r["info"]["test_frames"].values())
    assert frames == 2 * FRAMES
    for cap in ("80", "50"):
        assert {r[m]["depth"][cap]["n"] for m in ("trained", "untrained", "train_mean_depth")} == {frames}
    for seq in r["info"]["test_sequences"]:
        methods = ("trained", "trained_geometric", "untrained", "zero_motion", "constant_velocity")
        ns = {r[m]["pose"][seq]["snippet"]["n"] for m in methods}
        assert ns == {FRAMES - 4}
    # The zero-motion errors are the ground truth's own motion: its positions are all 0.
    traj = np.loadtxt(demo.out / "trajectories" / "zero_motion_02.txt").reshape(-1, 3, 4)
    np.testing.assert_array_equal(traj[:, :, 3], 0.0)


def test_verdict_matches_the_numbers(demo):
    r = demo.report
    md = (demo.out / "report.md").read_text()
    checks = r["verdict"]["checks"]
    required = [c for c in checks if c["required"]]
    # abs_rel vs untrained and train mean at 2 caps; per test sequence: ATE vs zero motion,
    # RE at most half of zero motion's, the turns followed (yaw gain)
    assert len(required) == 4 + 2 * 3
    for c in checks:
        if c["kind"] == "depth":
            cap = c["where"].split("cap ")[1].split(" ")[0]
            assert c["trained"] == r["trained"]["depth"][cap]["abs_rel"]
            assert c["other"] == r[c["baseline"]]["depth"][cap]["abs_rel"]
        elif c["metric"] == "yaw_gain":
            seq = c["where"].rsplit(" ", 1)[1]
            motion = r["trained"]["pose"][seq]["motion"]
            assert c["trained"] == motion["yaw_gain"]
            assert c["passed"] == (REPORT.YAW_GAIN_RANGE[0] <= motion["yaw_gain"] <= REPORT.YAW_GAIN_RANGE[1]
                                   and motion["yaw_corr"] >= REPORT.MIN_YAW_CORR)
        else:
            seq = c["where"].rsplit(" ", 1)[1]
            assert c["trained"] == r["trained"]["pose"][seq]["snippet"][c["metric"]]
            assert c["other"] == r[c["baseline"]]["pose"][seq]["snippet"][c["metric"]]
        if c["metric"] in ("abs_rel", "ate_mean"):
            assert c["passed"] == (c["trained"] < (1 - MIN_RELATIVE_GAIN) * c["other"])
            assert ("does NOT beat" in c["text"]) == (not c["passed"])
        elif c["metric"] == "re_mean":
            assert c["passed"] == (c["trained"] <= REPORT.MAX_RE_RATIO * c["other"])
        assert f"{'✔' if c['passed'] else '✘'} {c['text']}" in md
    learned = all(c["passed"] for c in required)
    assert r["verdict"]["learned"] == learned == demo.learned
    assert ("**LEARNED.**" if learned else "**NOT LEARNED.**") in md
    assert r["verdict"]["summary"] in md


def test_phases_are_timed(demo):
    phases = demo.report["info"]["phases_s"]
    assert list(phases) == ["render", "init", "evaluate untrained", "train", "evaluate trained", "baselines and report"]
    assert all(v >= 0 for v in phases.values())
    assert demo.report["info"]["total_s"] >= sum(phases.values())


def test_a_foreign_folder_is_refused_and_bad_minutes_are_user_errors(tmp_path, capsys):
    from savo.cli.main import main

    (tmp_path / "mine.txt").write_text("not a demo")
    assert main(["demo", "--out", str(tmp_path), "--minutes", "1"]) == 2
    assert "was not written by savo demo" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path / "new"), "--minutes", "0"]) == 2
    assert "--minutes must be a positive number" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path / "new"), "--extra-train", "-1"]) == 2
    assert "extra training sequences must be 0 or more" in capsys.readouterr().err


def test_the_report_splits_the_snippets_by_turning(demo):
    r = demo.report
    md = (demo.out / "report.md").read_text()
    assert "where the ground truth turns" in md and "Lean right (°)" in md
    for seq in r["info"]["test_sequences"]:
        for method in ("trained", "constant_velocity"):
            snippet = r[method]["pose"][seq]["snippet"]
            split = snippet["by_turning"]
            n = split["turning"]["n"] + split["straight"]["n"]
            assert n == snippet["n"]
            parts = [split[k]["n"] * split[k]["ate_mean"] for k in ("turning", "straight") if split[k]["n"]]
            assert sum(parts) / n == pytest.approx(snippet["ate_mean"], rel=1e-9)
        motion = r["trained"]["pose"][seq]["motion"]
        assert "lateral_lean_deg" in motion and "vertical_lean_deg" in motion


def test_the_geometric_row_is_savo_infers_default_pose(demo):
    """Beside the network's steps (the verdict's), the demo reports the same pass through
    savo infer's default geometric pose: one pose a frame, starting at the identity, its own
    (not the network's steps renamed), and as accurate against the world's exact poses as
    the geometry is on frames of the CPU preset's size (64x192; at 64x96 it declines 95 % of
    the pairs for too few correspondences and the row is the network's fallback).

    The rotation and direction come from the essential matrix, whatever the 4-step network
    learned; measured on the two test drives: snippet ATE 0.022 / 0.034 m (zero motion
    0.89 / 0.95), snippet RE 0.16 / 0.27 degrees (zero motion 0.65 / 1.52), KITTI t_err
    4.3 / 4.2 %. Bounds: about twice the measured worst (0.06 m, 0.5 degrees, 8 %), and
    at most a tenth of zero motion's snippet ATE.
    """
    from savo.eval.pose_metrics import evaluate_pose
    from savo.io.poses import Trajectory, read_kitti_poses

    out = demo.out
    (world,) = (out / "data").glob("synth-*")
    for seq in demo.report["info"]["test_sequences"]:
        network = np.loadtxt(out / "trajectories" / f"trained_{seq}.txt").reshape(-1, 3, 4)
        geometric = np.loadtxt(out / "trajectories" / f"trained_geometric_{seq}.txt").reshape(-1, 3, 4)
        assert geometric.shape == network.shape == (FRAMES, 3, 4) and np.all(np.isfinite(geometric))
        np.testing.assert_allclose(geometric[0], np.eye(4)[:3], atol=1e-9)
        assert not np.allclose(geometric, network, atol=1e-6)

        exact = read_kitti_poses(world / "poses" / f"{seq}.txt")
        idx = np.arange(FRAMES)
        gt = Trajectory(exact[:FRAMES], idx)
        pred = Trajectory(read_kitti_poses(out / "trajectories" / f"trained_geometric_{seq}.txt"), idx)
        still = Trajectory(np.tile(np.eye(4), (FRAMES, 1, 1)), idx)
        snippet = evaluate_pose(gt, pred, "snippet", snippet_length=5)
        zero = evaluate_pose(gt, still, "snippet", snippet_length=5)
        kitti = evaluate_pose(gt, pred, "kitti")
        assert snippet["ate_mean"] < 0.06 and snippet["ate_mean"] < 0.1 * zero["ate_mean"], (seq, snippet, zero)
        assert snippet["re_mean_deg"] < 0.5, (seq, snippet)
        assert kitti["t_err"] < 8.0, (seq, kitti)
    md = (out / "report.md").read_text()
    assert "Trained, geometric pose" in md
    assert "with savo infer's default geometric pose" in demo.report["verdict"]["summary"]
