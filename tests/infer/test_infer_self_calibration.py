"""The self-calibration stage (savo.infer.engine.self_calibration), ``savo calibrate`` and
``savo infer`` without intrinsics, on the ray-cast hall of calibration_world.py (exact K)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibration_world import flows, intrinsics, path, render
from infer_fixtures import write_folder
from savo.cli.main import main
from savo.geometry.self_calibration import estimate_intrinsics, prior_intrinsics
from savo.infer.engine.self_calibration import SelfCalibrationStage, calibrate_frames, intrinsics_record
from savo.infer.stream.calibration import DISAGREEMENT, check_given_intrinsics

HW = (128, 320)  # at least 320 wide: the geometry resolution is the native one
K_TRUE = intrinsics(60.0, HW)


def _frames(n: int = 28, yaw: float = 2.0) -> list[np.ndarray]:
    return [render(T, K_TRUE, HW) for T in path(n, yaw_deg_per_frame=yaw)]


@pytest.fixture(scope="module")
def turning() -> list[np.ndarray]:
    return _frames()



def test_stage_gives_what_the_geometry_gives_on_the_whole_clip(turning):
    """Frame by frame, keeping only the last window's flows, the stage's windows and answer
    are those of estimate_intrinsics over all the clip's flows (the same DIS flows), and the
    answer is within 2 % at the native size, square pixels."""
    stage = SelfCalibrationStage(HW)
    for f in turning:
        stage.add(f)
        assert len(stage._windows) <= stage.settings.window - 1  # bounded memory: the last window's flows
    cal = stage.estimate()
    whole = estimate_intrinsics(*flows(turning))
    np.testing.assert_allclose(cal.K, whole.K, rtol=1e-9)
    assert cal.estimate.observed and cal.frames == len(turning) and cal.native_hw == HW
    assert abs(cal.K[0, 0] / K_TRUE[0, 0] - 1.0) < 0.02 and cal.K[1, 1] == cal.K[0, 0]
    with pytest.raises(ValueError, match="stream's frames"):
        stage.add(turning[0][:64])


def test_the_backward_flows_on_a_second_thread_change_nothing(turning):
    """With a worker for the backward flows (savo infer's warm-up), the stage's windows,
    estimate and kept flows are those of one thread, to the bit."""
    from savo.infer.engine.known_flows import KnownFlows
    from savo.infer.engine.threads import Worker

    worker = Worker()
    try:
        stages = [SelfCalibrationStage(HW, known_flows=KnownFlows()), SelfCalibrationStage(HW, known_flows=KnownFlows(), worker=worker)]
        for f in turning[:20]:
            for stage in stages:
                stage.add(f)
    finally:
        worker.close()
    one, two = stages
    assert [(w.first_frame, w.reverse) for w in one.windows] == [(w.first_frame, w.reverse) for w in two.windows]
    assert one.windows and any(w.reverse for w in one.windows)
    assert all(np.array_equal(a.tracks, b.tracks) for a, b in zip(one.windows, two.windows))
    np.testing.assert_array_equal(one.estimate().K, two.estimate().K)
    kept = [[f.tobytes() for pair in stage.known_flows._pairs.values() for f in pair] for stage in stages]
    assert kept[0] == kept[1] and len(kept[0]) == 2 * 19


def test_warm_up_stops_once_settled_and_reads_at_most_max_frames(turning):
    """calibrate_frames stops at the first check whose estimate is settled (sd within
    target_sd) and otherwise reads up to max_frames."""
    settled = calibrate_frames(iter(turning), min_frames=20, check_every=8, target_sd=0.05)
    assert settled.frames == 20 and settled.estimate.observed
    capped = calibrate_frames(iter(turning), min_frames=20, check_every=8, target_sd=1e-9, max_frames=24)
    assert capped.frames == 24
    with pytest.raises(ValueError, match="no frame"):
        calibrate_frames(iter([]))


def test_straight_warm_up_keeps_the_prior_and_the_record_says_why():
    """A straight drive: the prior at the native size, the record's source 'prior' with the
    reason, JSON without NaN or infinity."""
    cal = calibrate_frames(iter(_frames(20, yaw=0.0)), min_frames=20)
    assert not cal.estimate.observed
    np.testing.assert_allclose(cal.K, prior_intrinsics(HW))
    rec = intrinsics_record(cal.K, cal.estimate.source, cal)
    assert rec["source"] == "prior" and "does not show" in rec["reason"] and rec["sd_log_f"] is None
    json.dumps(rec, allow_nan=False)
    assert intrinsics_record(K_TRUE, "given") == {
        "fx": K_TRUE[0, 0], "fy": K_TRUE[1, 1], "cx": K_TRUE[0, 2], "cy": K_TRUE[1, 2], "source": "given"}


def test_given_intrinsics_that_disagree_with_the_video_get_a_warning(turning, caplog):
    """A focal length 20 % off what the video shows: a warning naming both; 5 % off: none;
    nothing against the prior of a video that does not show it."""
    cal = calibrate_frames(iter(turning))
    wrong = K_TRUE.copy()
    wrong[0, 0] = wrong[1, 1] = 1.2 * cal.K[0, 0]
    with caplog.at_level("WARNING"):
        text = check_given_intrinsics(wrong, cal, "--fx")
    assert text is not None and f"{wrong[0, 0]:.1f}" in text and f"{cal.K[0, 0]:.1f}" in caplog.text
    close = K_TRUE.copy()
    close[0, 0] = close[1, 1] = 1.05 * cal.K[0, 0]
    assert 1.05 < DISAGREEMENT and check_given_intrinsics(close, cal, "--fx") is None
    straight = calibrate_frames(iter(_frames(20, yaw=0.0)))
    assert check_given_intrinsics(wrong, straight, "--fx") is None


def test_savo_calibrate_writes_a_calib_file_savo_reads(turning, tmp_path, capsys):
    """savo calibrate on a folder of the turning drive: a calib file whose K (read by
    savo.io.kitti.intrinsics_from_calib, as savo infer --calib does) is within 2 % of the
    truth, and the record beside it; on a straight drive: an error naming the reason and
    nothing written, unless --allow-prior."""
    from savo.io.kitti import intrinsics_from_calib

    out = tmp_path / "calib.txt"
    folder = str(write_folder(tmp_path / "frames", turning))
    rc = main(["calibrate", "--input", folder, "--out", str(out), "--json", str(tmp_path / "c.json")])
    stdout = capsys.readouterr().out
    assert rc == 0 and "estimated from" in stdout
    K = np.asarray(intrinsics_from_calib(out))
    assert abs(K[0, 0] / K_TRUE[0, 0] - 1.0) < 0.02 and K[1, 1] == K[0, 0]
    assert json.loads((tmp_path / "c.json").read_text())["source"] == "estimated"
    wrong = tmp_path / "wrong.txt"
    wrong.write_text(f"P2: {1.3 * K[0, 0]} 0 {K[0, 2]} 0 0 {1.3 * K[0, 0]} {K[1, 2]} 0 0 0 1 0\n")
    capsys.readouterr()
    rc = main(["calibrate", "--input", str(tmp_path / "frames"),
               "--out", str(tmp_path / "c2.txt"), "--check", str(wrong)])
    assert rc == 0 and "differs from the one the video shows" in capsys.readouterr().err

    straight = tmp_path / "straight"
    straight.mkdir()
    folder = str(write_folder(straight / "frames", _frames(20, yaw=0.0)))
    rc = main(["calibrate", "--input", folder, "--out", str(straight / "calib.txt")])
    err = capsys.readouterr().err
    assert rc == 2 and "does not show the focal length" in err and not (straight / "calib.txt").exists()
    rc = main(["calibrate", "--input", folder, "--out", str(straight / "calib.txt"), "--allow-prior"])
    assert rc == 0
    np.testing.assert_allclose(intrinsics_from_calib(straight / "calib.txt"), prior_intrinsics(HW), atol=1e-6)


def test_savo_infer_without_intrinsics_estimates_them(turning, tiny_ckpt, tmp_path, capsys):
    """savo infer on the turning drive with no --calib / --fx: the warm-up estimates K
    (summary.json's intrinsics: source estimated, frames, confidence), calib.txt holds it at
    the native size, and the geometric pose runs (no step falls back for want of intrinsics);
    given --fx, the record says 'given'."""
    from savo.io.kitti import intrinsics_from_calib

    folder = str(write_folder(tmp_path / "frames", turning))
    out = tmp_path / "out"
    rc = main(["infer", "--quiet", "--checkpoint", str(tiny_ckpt), "--input", folder, "--out", str(out),
               "--no-colormap", "--no-plot"])
    assert rc == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    rec = summary["intrinsics"]
    assert rec["source"] == "estimated" and rec["frames_read"] == len(turning) and 0 < rec["confidence"] <= 1
    assert abs(rec["fx"] / K_TRUE[0, 0] - 1.0) < 0.02
    np.testing.assert_allclose(intrinsics_from_calib(out / "calib.txt"), [[rec["fx"], 0, rec["cx"]], [0, rec["fy"], rec["cy"]],
                                                                        [0, 0, 1]], rtol=1e-9)
    assert "fallback:no_intrinsics" not in summary["pose"]["sources"]
    given = tmp_path / "given"
    rc = main(["infer", "--quiet", "--checkpoint", str(tiny_ckpt), "--input", folder, "--out", str(given),
               "--fx", "250", "--no-colormap", "--no-plot", "--max-frames", "4"])
    assert rc == 0
    assert json.loads((given / "summary.json").read_text())["intrinsics"]["source"] == "given"


def test_a_straight_metric_run_on_the_prior_says_its_metres_follow_the_focal_length(tiny_ckpt, tmp_path, capsys):
    """No intrinsics, a straight drive, --camera-height: the road turns the prior's focal length
    into metres (a depth is f h / (v - cy)), so the warning that the prior is used says the
    path's length scales with it; without --camera-height it does not (no metres claimed)."""
    folder = str(write_folder(tmp_path / "frames", _frames(20, yaw=0.0)))
    common = ["infer", "--checkpoint", str(tiny_ckpt), "--input", folder, "--no-colormap", "--no-plot"]
    assert main(common + ["--out", str(tmp_path / "metric"), "--camera-height", "1.5"]) == 0
    err = capsys.readouterr().err
    assert "the prior fx" in err and "the path's length scales with the focal length" in err
    assert json.loads((tmp_path / "metric" / "summary.json").read_text())["intrinsics"]["source"] == "prior"
    assert main(common + ["--out", str(tmp_path / "units")]) == 0
    err = capsys.readouterr().err
    assert "the prior fx" in err and "scales with the focal length" not in err


def test_odometry_without_intrinsics_calibrates_its_stream(turning, tiny_ckpt):
    """savo.Odometry with no K: the warm-up's frames take the network's pose, the frame whose
    estimate settles fixes the intrinsics (within 2 %), and from the next frame the geometric
    stage runs; the trajectory is continuous (each pose is the last one times the step, so
    nothing jumps when the intrinsics arrive); self_calibrate=False keeps the network's pose."""
    from savo.infer.engine.odometry import Odometry
    from savo.infer.engine.self_calibration import WarmUp

    rule = WarmUp(max_frames=28, min_frames=20, check_every=4, target_sd=0.05)
    vo = Odometry.from_checkpoint(tiny_ckpt, warm_up=rule)
    for f in turning:
        vo.step(np.repeat(f[..., None], 3, axis=2))
    assert vo.intrinsics_source == "estimated" and vo.calibration.frames == 20
    assert abs(vo.native_intrinsics[0, 0] / K_TRUE[0, 0] - 1.0) < 0.02
    sources = vo.pose_sources
    # frames 1-18 are the warm-up; the 20th frame (index 19) settles it, and the geometric stage,
    # which has just solved the warm-up's frames again, observes it against frame 18
    assert sources[1:19] == ["fallback:no_intrinsics"] * 18
    assert "fallback:no_intrinsics" not in sources[19:] and sources[19] == "geometric"
    traj, rel = vo.trajectory, vo.relative_poses
    np.testing.assert_allclose(traj[1:], traj[:-1] @ rel, atol=1e-9)
    off = Odometry.from_checkpoint(tiny_ckpt, warm_up=rule, self_calibrate=False)
    for f in turning[:22]:
        off.step(np.repeat(f[..., None], 3, axis=2))
    assert off.intrinsics_source is None and set(off.pose_sources[1:]) == {"fallback:no_intrinsics"}


def _step_rotation_errors(poses: np.ndarray, truth: list[np.ndarray]) -> np.ndarray:
    """Degrees between each step's rotation and the truth's."""
    from savo.geometry.two_view import rotation_angle_deg

    out = []
    for i in range(1, len(poses)):
        step = np.linalg.inv(poses[i - 1]) @ poses[i]
        true = np.linalg.inv(truth[i - 1]) @ truth[i]
        out.append(rotation_angle_deg(step[:3, :3] @ true[:3, :3].T))
    return np.array(out)


def test_a_live_warm_up_is_solved_again_for_the_refined_trajectory(turning, tiny_ckpt):
    """A live stream cannot be read twice: its warm-up frames take the network's pose online.
    When the estimate settles, the kept warm-up frames go through the geometric stage with it,
    and the refined trajectory has their geometric steps (the online trajectory keeps what it
    handed out). refine=False leaves the refined trajectory the online one."""
    from savo.infer.engine.odometry import Odometry
    from savo.infer.engine.self_calibration import WarmUp

    rule = WarmUp(max_frames=28, min_frames=20, check_every=4, target_sd=0.05)
    truth = path(len(turning), yaw_deg_per_frame=2.0)
    vo = Odometry.from_checkpoint(tiny_ckpt, warm_up=rule)
    handed = []
    for i, f in enumerate(turning):
        result = vo.process(np.repeat(f[..., None], 3, axis=2))
        if i < 19:
            assert result.refined == () or [k for k, _ in result.refined] == [0]  # held back until it settles
        handed += [k for k, _ in result.refined]
    handed += [k for k, _ in vo.flush_refinement()]
    assert handed == list(range(len(turning)))  # every frame once, in order
    assert vo.warm_up_resolved["frames"] == 18 and vo.warm_up_resolved["geometric"] >= 16
    online = _step_rotation_errors(vo.trajectory[:19], truth[:19])
    refined = _step_rotation_errors(vo.refined_trajectory[:19], truth[:19])
    assert np.median(refined) < 0.1 and np.median(refined) < 0.2 * np.median(online)
    off = Odometry.from_checkpoint(tiny_ckpt, warm_up=rule, refine=False)
    for f in turning[:22]:
        off.process(np.repeat(f[..., None], 3, axis=2))
    off.flush_refinement()
    assert off.warm_up_resolved is None
    np.testing.assert_allclose(off.refined_trajectory, off.trajectory, atol=1e-12)


def _straight_then_turning(n: int, straight: int = 16):
    truth = path(n, yaw_deg_per_frame=2.0, turn_frames=(straight, n))
    return truth, [render(T, K_TRUE, HW) for T in truth]


def test_the_prior_is_replaced_once_the_video_turns(tiny_ckpt):
    """A warm-up over a straight start keeps the prior (fx 0.7 w, 19 % short of this camera's);
    the stream goes on estimating from the geometric stage's own flows, and once the turns
    settle an estimate it replaces the prior from the next frame: the focal length within 2 %,
    the steps' rotation after it far closer to the truth than the prior's were in the same
    turns, the next step geometric (the stage starts again primed with the last frame), and
    the trajectory continuous."""
    from savo.infer.engine.odometry import Odometry
    from savo.infer.engine.self_calibration import WarmUp

    truth, frames = _straight_then_turning(56)
    vo = Odometry.from_checkpoint(tiny_ckpt, warm_up=WarmUp(max_frames=16, min_frames=16, check_every=4, target_sd=0.05))
    for f in frames:
        vo.process(np.repeat(f[..., None], 3, axis=2))
    k = vo.prior_replaced_at
    assert k is not None and 20 < k < 56 and vo.intrinsics_source == "estimated"
    assert abs(vo.native_intrinsics[0, 0] / K_TRUE[0, 0] - 1.0) < 0.02
    assert vo.pose_sources[k] == "geometric"
    errors = _step_rotation_errors(vo.trajectory, truth)  # errors[i]: the step into frame i + 1
    assert np.median(errors[k:]) < 0.1 and np.median(errors[k:]) < 0.3 * np.median(errors[16:k - 1])
    traj, rel = vo.trajectory, vo.relative_poses
    np.testing.assert_allclose(traj[1:], traj[:-1] @ rel, atol=1e-9)


def test_savo_infer_replaces_a_prior_as_the_turns_come(tiny_ckpt, tmp_path, capsys, monkeypatch):
    """savo infer whose warm-up (here 16 frames) saw only a straight start: the run starts with
    the prior and says so, the estimate replaces it during the run (a warning with the frame),
    and summary.json's intrinsics and calib.txt hold the estimate with the frame it took over;
    a run stopped after that and resumed goes on with the estimate (stream.json keeps it)."""
    import savo.infer.stream.run as run
    from savo.io.kitti import intrinsics_from_calib

    monkeypatch.setattr(run, "SELF_CALIBRATION_FRAMES", 16)
    _, frames = _straight_then_turning(80)
    out = tmp_path / "out"
    rc = main(["infer", "--checkpoint", str(tiny_ckpt), "--input", str(write_folder(tmp_path / "frames", frames)), "--out", str(out),
               "--no-colormap", "--no-plot"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "the prior fx" in err and "replaces the prior" in err
    rec = json.loads((out / "summary.json").read_text())["intrinsics"]
    assert rec["source"] == "estimated" and 16 < rec["prior_until_frame"] < 80
    assert abs(rec["fx"] / K_TRUE[0, 0] - 1.0) < 0.02
    assert intrinsics_from_calib(out / "calib.txt")[0, 0] == pytest.approx(rec["fx"], rel=1e-9)
    stopped = tmp_path / "stopped"
    folder = str(tmp_path / "frames")
    args = ["infer", "--quiet", "--checkpoint", str(tiny_ckpt), "--input", folder, "--out", str(stopped), "--no-colormap",
            "--no-plot"]
    assert main(args + ["--max-frames", str(rec["prior_until_frame"] + 5)]) == 0
    assert main(args + ["--resume"]) == 0
    resumed = json.loads((stopped / "summary.json").read_text())["intrinsics"]
    assert resumed["source"] == "estimated" and resumed["prior_until_frame"] == rec["prior_until_frame"]
    assert resumed["fx"] == pytest.approx(rec["fx"], rel=1e-9)
    assert intrinsics_from_calib(stopped / "calib.txt")[0, 0] == pytest.approx(rec["fx"], rel=1e-9)


def test_stream_calibration_keeps_its_memory_bounded(turning):
    """The running estimate keeps only its last ``max_windows`` turning windows and their
    cached fits (an endless stream that never settles must not grow), and a pair without
    flows starts the tracks again."""
    from savo.infer.engine.self_calibration import StreamCalibration

    forward, backward, gradients = flows(turning)
    stream = StreamCalibration(HW, HW, max_sd=0.0, max_windows=2)  # never settles
    for i, (fw, bw) in enumerate(zip(forward, backward)):
        assert stream.add(i + 1, (fw, bw), gradients[i], gradients[i + 1]) is None
    kept = [(w.first_frame, w.reverse) for w in stream.windows]
    assert len(kept) == 2 and kept == sorted(kept) and kept[-1][0] >= len(forward) - stream.settings.window
    assert stream._fits and all(key[1] in kept for key in stream._fits)
    stream.add(len(turning), None, None)
    assert not len(stream._windows)
