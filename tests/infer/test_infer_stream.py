"""Long and live streams (issue 41): outputs written as the frames finish, nothing lost
when a run is stopped or killed, ``--resume``, live sources (a camera, a URL), bad frames
in the middle, intrinsics that do not fit the frames."""

from __future__ import annotations

import http.server
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from infer_fixtures import scene_frames, write_folder
from robustness_helpers import user_error
from savo.cli.main import main
from savo.io.poses import read_kitti_poses
from savo.io.poses import read_trajectory as read_tum
from test_infer_ground_scale import FX, plane_engine  # noqa: F401 (the stand-in engine fixture)

REPO = Path(__file__).resolve().parents[2]


def _infer(capsys, ckpt, inp, out, *extra) -> tuple[int, str]:
    rc = main([str(a) for a in ("infer", "--quiet", "--no-plot", "--checkpoint", ckpt, "--input", inp, "--out", out, *extra)])
    _, err = capsys.readouterr()
    return rc, err


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _records(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]


def _frames(out: Path) -> list[dict]:
    return [r for r in _records(out) if "frame" in r]


def _assert_whole_files(out: Path) -> int:
    """Every line of the per-frame files is whole and parses; each frame record has its
    depth map and its two trajectory lines. Returns the frames recorded."""
    done = len(_frames(out))
    for name in ("frames.jsonl", "trajectory_kitti.txt", "trajectory_tum.txt"):
        assert (out / name).read_bytes().endswith(b"\n"), name  # SIGKILL between lines: no torn one
    assert len(read_kitti_poses(out / "trajectory_kitti.txt")) in (done, done + 1)
    assert len(read_tum(out / "trajectory_tum.txt").poses) in (done, done + 1)
    refined = out / "trajectory_refined_kitti.txt"  # written as keyframe stretches close: at most the frames done
    assert refined.read_bytes() in (b"",) or refined.read_bytes().endswith(b"\n")
    assert len(refined.read_bytes().splitlines()) <= done + 1
    assert all((out / "depth" / f"{i:06d}.png").is_file() for i in range(done))
    return done


@pytest.fixture
def long_folder(tmp_path):
    return write_folder(tmp_path / "long", scene_frames(60, hw=(64, 96), shift=1))


# ------------------------------------------------------------------ stopped and killed runs
def _start(ckpt, inp, out, *extra) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(REPO / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "savo.cli.main", "infer", "--quiet", "--no-plot", "--checkpoint", str(ckpt),
           "--input", str(inp), "--out", str(out), *extra]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _when_frames_done(proc: subprocess.Popen, out: Path, n: int, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    records = out / "frames.jsonl"
    while time.monotonic() < deadline and proc.poll() is None:
        if records.is_file() and records.read_bytes().count(b"\n") >= n:
            return
        time.sleep(0.02)
    proc.kill()
    raise AssertionError(f"the run ended or hung before {n} frames: {proc.stderr.read().decode()[-2000:]}")


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_ctrl_c_and_sigterm_end_cleanly_with_the_summary(sig, code, baseline_ckpt, long_folder, tmp_path):
    out = tmp_path / "out"
    proc = _start(baseline_ckpt, long_folder, out)
    _when_frames_done(proc, out, 3)
    proc.send_signal(sig)
    assert proc.wait(timeout=60) == code, proc.stderr.read().decode()[-2000:]
    summary = _summary(out)
    assert summary["stopped"] == sig.name
    done = _assert_whole_files(out)
    assert 3 <= done < 60 and summary["frames"] == done
    assert len(read_kitti_poses(out / "trajectory_kitti.txt")) == done  # a clean stop: every line has its record
    assert len(read_kitti_poses(out / "trajectory_refined_kitti.txt")) == done  # and the refined file is closed


def test_sigkill_leaves_whole_files_and_resume_joins_without_a_jump(baseline_ckpt, long_folder, tmp_path, capsys):
    """The single-view baseline (no LSTM) makes each step a function of its two frames and
    of the flow its DIS started from (the last pair's: the resumed run's first pair starts
    from zero), so the resumed trajectory equals the uninterrupted one to that start's
    difference (measured 4e-4 at most; a jump at the join would be a whole step)."""
    whole = tmp_path / "whole"
    assert _infer(capsys, baseline_ckpt, long_folder, whole)[0] == 0
    out = tmp_path / "out"
    proc = _start(baseline_ckpt, long_folder, out)
    _when_frames_done(proc, out, 5)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert not (out / "summary.json").exists()
    done = _assert_whole_files(out)
    assert done < 60
    rc, err = _infer(capsys, baseline_ckpt, long_folder, out, "--resume")
    assert rc == 0, err
    assert _summary(out)["resumed_from_frame"] == done and _summary(out)["frames"] == 60
    np.testing.assert_allclose(read_kitti_poses(out / "trajectory_kitti.txt"), read_kitti_poses(whole / "trajectory_kitti.txt"), atol=2e-3)
    assert [r["frame"] for r in _frames(out)] == list(range(60))
    assert len(read_kitti_poses(out / "trajectory_refined_kitti.txt")) == 60  # the refined file joined too
    # its TUM file, written at the end: the refined poses with the frames' timestamps
    refined_tum, tum = read_tum(out / "trajectory_refined_tum.txt"), read_tum(out / "trajectory_tum.txt")
    assert refined_tum.format == "tum" and _summary(out)["outputs"]["trajectory_refined_tum"] == "trajectory_refined_tum.txt"
    np.testing.assert_allclose(refined_tum.timestamps, tum.timestamps)
    np.testing.assert_allclose(refined_tum.poses, read_kitti_poses(out / "trajectory_refined_kitti.txt"), atol=1e-6)


def test_resume_after_max_frames_continues_the_lstm_model(tiny_ckpt, long_folder, tmp_path, capsys):
    """With an LSTM the state restarts at the join (the engine re-primed on the last frame
    done): the frames before stay as they were, the next steps compose onto the last pose."""
    out = tmp_path / "out"
    assert _infer(capsys, tiny_ckpt, long_folder, out, "--max-frames", "20")[0] == 0
    assert _summary(out)["stopped"] == "max_frames"
    before = read_kitti_poses(out / "trajectory_kitti.txt")
    rc, err = _infer(capsys, tiny_ckpt, long_folder, out, "--resume")
    assert rc == 0, err
    after = read_kitti_poses(out / "trajectory_kitti.txt")
    assert after.shape == (60, 4, 4) and np.array_equal(after[:20], before)
    steps = np.linalg.norm(np.diff(after[:, :3, 3], axis=0), axis=1)
    assert steps[19] < 5 * np.median(steps) + 1e-9  # the join is a step like the others, not a jump
    tum = read_tum(out / "trajectory_tum.txt")
    np.testing.assert_allclose(tum.timestamps, np.arange(60) / 10.0)  # the timestamps go on too
    assert (out / "depth" / "000059.png").is_file()


def test_resume_with_other_settings_or_nothing_to_resume(tiny_ckpt, long_folder, tmp_path, capsys, caplog):
    out = tmp_path / "out"
    assert _infer(capsys, tiny_ckpt, long_folder, out, "--max-frames", "3")[0] == 0
    rc, err = _infer(capsys, tiny_ckpt, long_folder, out, "--resume", "--scale", "2")
    assert rc == 2 and "holds a run with other settings (depth_scale 1.0 -> 2.0" in user_error(err, "--resume")
    rc, err = _infer(capsys, tiny_ckpt, long_folder, out, "--resume", "--pose", "network")
    assert rc == 2 and "pose 'geometric' -> 'network'" in user_error(err, "--resume")
    rc, err = _infer(capsys, tiny_ckpt, long_folder, out, "--resume", "--no-depth-fusion")
    assert rc == 2 and "fuse_depth True -> False" in user_error(err, "--resume")
    rc, err = _infer(capsys, tiny_ckpt, long_folder, out, "--resume", "--fine-flow")
    assert rc == 2 and "fine_flow False -> True" in user_error(err, "--resume")
    fresh = tmp_path / "fresh"
    rc, err = _infer(capsys, tiny_ckpt, long_folder, fresh, "--resume", "--max-frames", "2")
    assert rc == 0 and "holds no frame done; starting from the first frame" in caplog.text
    assert len(_frames(fresh)) == 2


@pytest.mark.usefixtures("plane_engine")
def test_camera_height_run_stopped_and_resumed_is_scaled_as_a_whole(tiny_ckpt, tmp_path, capsys):
    """The depth maps wait for the scale in depth_spill.f32, kept while the input is not done
    so that a resumed run fits and scales every frame; removed at the end. (The stand-in
    engine of test_infer_ground_scale: a ground plane in every frame, known scale.)"""
    folder = write_folder(tmp_path / "in", scene_frames(16))
    cam = ("--fx", FX, "--camera-height", "1.5", "--pose", "network")  # the ground-plane scale of the depth
    whole = tmp_path / "whole"
    assert _infer(capsys, tiny_ckpt, folder, whole, "--max-frames", "12", *cam)[0] == 0
    # --max-frames 12 ends at 12 of 16: the spill stays for a resume; a run to the end removes it.
    assert (whole / "depth_spill.f32").is_file() and _summary(whole)["outputs"]["depth_spill"] == "depth_spill.f32"
    out = tmp_path / "out"
    assert _infer(capsys, tiny_ckpt, folder, out, "--max-frames", "5", *cam)[0] == 0
    assert _summary(out)["ground_plane"]["frames_fitted"] == 5
    rc, err = _infer(capsys, tiny_ckpt, folder, out, "--resume", "--max-frames", "12", *cam)
    assert rc == 0, err
    a, b = _summary(out), _summary(whole)
    assert a["ground_plane"]["frames_fitted"] == 12 and a["ground_plane"]["scale"] == pytest.approx(b["ground_plane"]["scale"], rel=1e-9)
    assert a["units"].startswith("metres")
    np.testing.assert_allclose(read_kitti_poses(out / "trajectory_kitti.txt"), read_kitti_poses(whole / "trajectory_kitti.txt"), atol=1e-9)
    for i in (2, 11):  # a frame of the first run and one of the resumed run, both in metres
        depth = cv2.imread(str(out / "depth" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(depth, cv2.imread(str(whole / "depth" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED))
    assert _infer(capsys, tiny_ckpt, folder, out, "--resume", *cam)[0] == 0  # to the end of the input
    assert not (out / "depth_spill.f32").exists() and _summary(out)["stopped"] is None
    assert _summary(out)["ground_plane"]["frames_fitted"] == 16


# ------------------------------------------------------------------ bad frames in the middle
def test_unreadable_file_in_the_middle_is_skipped_and_counted(tiny_ckpt, tmp_path, capsys, caplog):
    folder = write_folder(tmp_path / "in", scene_frames(6))
    (folder / "000002.png").write_bytes(b"garbage")
    out = tmp_path / "out"
    rc, err = _infer(capsys, tiny_ckpt, folder, out)
    assert rc == 0, err
    assert "000002.png: cannot decode image (not an image or corrupt); skipped" in caplog.text
    summary = _summary(out)
    assert summary["frames"] == 5 and summary["skipped"]["unreadable"] == 1
    assert summary["sources"] == ["000000.png", "000001.png", "000003.png", "000004.png", "000005.png"]
    skips = [r for r in _records(out) if "skipped" in r]
    assert skips == [{"source_index": 2, "source": "000002.png", "skipped": "unreadable",
                      "detail": "cannot decode image (not an image or corrupt); skipped"}]
    # The TUM timestamps keep the gap (source position / fps).
    np.testing.assert_allclose(read_tum(out / "trajectory_tum.txt").timestamps, [0.0, 0.1, 0.3, 0.4, 0.5])


def test_frozen_and_blank_stretches_are_skipped_and_add_no_motion(baseline_ckpt, tmp_path, capsys):
    frames = scene_frames(5)
    stream = [frames[0], frames[1], frames[1], frames[1], np.zeros_like(frames[1]), frames[2], frames[3], frames[4]]
    folder = write_folder(tmp_path / "in", stream)
    out = tmp_path / "out"
    assert _infer(capsys, baseline_ckpt, folder, out)[0] == 0
    summary = _summary(out)
    assert summary["skipped"] == {"unreadable": 0, "duplicate": 2, "blank": 1} and summary["frames"] == 5
    # The same five distinct frames without the frozen stretch give the same trajectory (to
    # where the pair after the stretch started its flow: the warm-up's flows of the plain
    # frames start from zero, the stage's from the last pair's; measured 4e-5).
    plain = tmp_path / "plain"
    assert _infer(capsys, baseline_ckpt, write_folder(tmp_path / "in2", frames), plain)[0] == 0
    np.testing.assert_allclose(read_kitti_poses(out / "trajectory_kitti.txt"), read_kitti_poses(plain / "trajectory_kitti.txt"), atol=1e-3)
    # --keep-duplicates processes them all.
    kept = tmp_path / "kept"
    assert _infer(capsys, baseline_ckpt, folder, kept, "--keep-duplicates")[0] == 0
    assert _summary(kept)["frames"] == 8


def test_frame_of_another_size_is_an_error_after_the_frames_before(tiny_ckpt, tmp_path, capsys):
    frames = scene_frames(5)
    folder = write_folder(tmp_path / "in", frames)
    cv2.imwrite(str(folder / "000003.png"), cv2.resize(frames[3], (100, 60)))
    out = tmp_path / "out"
    rc, err = _infer(capsys, tiny_ckpt, folder, out)
    assert rc == 2 and "is 100x60 but the stream started at 150x90" in user_error(err, folder / "000003.png")
    summary = _summary(out)
    assert summary["stopped"] == "error" and summary["frames"] == 3 and "100x60" in summary["error"]
    assert len(read_kitti_poses(out / "trajectory_kitti.txt")) == 3


def _video(path: Path, frames: list[np.ndarray], fps: float = 25.0) -> Path:
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    for f in frames:
        writer.write(np.ascontiguousarray(f[:, :, ::-1]))
    writer.release()
    return path


def test_truncated_video_ends_with_a_warning_and_the_frames_done(tiny_ckpt, tmp_path, capsys, caplog):
    video = _video(tmp_path / "v.avi", scene_frames(20, hw=(64, 96)))
    data = video.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: len(data) * 6 // 10])
    out = tmp_path / "out"
    rc, err = _infer(capsys, tiny_ckpt, cut, out)
    assert rc == 0, err
    summary = _summary(out)
    assert summary["input_end"] == "truncated" and 5 < summary["frames"] < 20
    assert "of the 20 its container states (a truncated file?)" in caplog.text
    assert len(read_kitti_poses(out / "trajectory_kitti.txt")) == summary["frames"]


# ------------------------------------------------------------------ live sources
class _Server:
    """An HTTP server on the loopback interface serving ``data`` once per request; with
    ``stall_after`` it sends that many bytes and then holds the connection silent."""

    def __init__(self, data: bytes, stall_after: int | None = None):
        release = self.release = threading.Event()

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_GET(self):
                self.send_response(200)
                self.send_header("Content-Type", "video/x-msvideo")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                try:
                    self.wfile.write(data if stall_after is None else data[:stall_after])
                    self.wfile.flush()
                except OSError:
                    return
                if stall_after is not None:
                    release.wait(30)

        self.server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        threading.Thread(target=self.server.serve_forever, daemon=True).start()
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/drive.avi"

    def close(self):
        self.release.set()
        self.server.shutdown()
        self.server.server_close()


def test_http_stream_reads_its_frame_rate_and_max_frames_ends_it(tiny_ckpt, tmp_path, capsys):
    server = _Server(_video(tmp_path / "v.avi", scene_frames(30, hw=(64, 96)), fps=12.5).read_bytes())
    try:
        out = tmp_path / "out"
        rc, err = _infer(capsys, tiny_ckpt, server.url, out, "--max-frames", "8")
        assert rc == 0, err
        summary = _summary(out)
        assert summary["input_kind"] == "stream" and summary["fps"] == 12.5 and summary["fps_from"] == "source"
        assert summary["frames"] == 8 and summary["stopped"] == "max_frames"
        rc, err = _infer(capsys, tiny_ckpt, server.url, tmp_path / "given", "--max-frames", "2", "--fps", "5")
        assert rc == 0 and _summary(tmp_path / "given")["fps"] == 5.0
    finally:
        server.close()


def test_max_seconds_ends_a_live_run(tiny_ckpt, tmp_path, capsys):
    server = _Server(_video(tmp_path / "v.avi", scene_frames(400, hw=(64, 96), shift=1)).read_bytes())
    try:
        out = tmp_path / "out"
        t0 = time.monotonic()
        rc, err = _infer(capsys, tiny_ckpt, server.url, out, "--max-seconds", "1")
        assert rc == 0, err
        assert time.monotonic() - t0 < 30
        summary = _summary(out)
        assert summary["stopped"] == "max_seconds" and 0 < summary["frames"] < 400
    finally:
        server.close()


def test_stream_that_stalls_ends_with_a_message_and_the_frames_done(tiny_ckpt, tmp_path, capsys, caplog):
    data = _video(tmp_path / "v.avi", scene_frames(30, hw=(64, 96))).read_bytes()
    server = _Server(data, stall_after=len(data) // 2)
    try:
        out = tmp_path / "out"
        t0 = time.monotonic()
        rc, err = _infer(capsys, tiny_ckpt, server.url, out, "--read-timeout", "1")
        assert rc == 0, err
        assert time.monotonic() - t0 < 30
        summary = _summary(out)
        assert summary["input_end"] == "stalled" and 5 < summary["frames"] < 30
        assert "the stream stalled; ended" in caplog.text
        assert len(read_kitti_poses(out / "trajectory_kitti.txt")) == summary["frames"]
    finally:
        server.close()


def test_camera_or_stream_that_does_not_open_is_one_error(tiny_ckpt, tmp_path, capsys):
    rc, err = _infer(capsys, tiny_ckpt, "/dev/video9", tmp_path / "out")
    assert rc == 2 and "cannot open camera /dev/video9" in user_error(err, "/dev/video9")
    rc, err = _infer(capsys, tiny_ckpt, "http://127.0.0.1:9/none.avi", tmp_path / "out", "--read-timeout", "2")
    assert rc == 2 and "cannot open the stream" in user_error(err, "http://127.0.0.1:9/none.avi")
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ intrinsics that do not fit
@pytest.mark.parametrize(
    "args, message",
    [
        (["--fx", "100", "--cx", "400"], "the principal point (400.0, 44.5) lies outside the 150x90 frames"),
        (["--fx", "-5"], "fx, fy > 0"),
        (["--fx", "0"], "fx, fy > 0"),
        (["--fx", "100", "--camera-height", "0"], "--camera-height must be a positive number of metres, got 0.0"),
        (["--fx", "100", "--camera-height", "-1.6"], "--camera-height must be a positive number of metres"),
    ],
)
def test_intrinsics_that_do_not_fit_the_frames(args, message, tiny_ckpt, tmp_path, capsys):
    folder = write_folder(tmp_path / "in", scene_frames(3))
    rc, err = _infer(capsys, tiny_ckpt, folder, tmp_path / "out", *args)
    assert rc == 2 and message in user_error(err)


def _raw_calib(path: Path, size: tuple[int, int], K: tuple[float, float, float, float]) -> Path:
    fx, fy, cx, cy = K
    path.write_text(f"S_rect_02: {size[0]:e} {size[1]:e}\nP_rect_02: {fx} 0 {cx} 0 0 {fy} {cy} 0 0 0 1 0\n")
    return path


def test_calib_of_another_image_size(tiny_ckpt, tmp_path, capsys, caplog):
    folder = write_folder(tmp_path / "in", scene_frames(3))  # 150x90
    # The full-size calibration of a camera whose frames were halved: scaled with a warning.
    calib = _raw_calib(tmp_path / "half.txt", (300, 180), (240.0, 240.0, 149.5, 89.5))
    out = tmp_path / "out"
    rc, err = _infer(capsys, tiny_ckpt, folder, out, "--calib", calib)
    assert rc == 0, err
    assert "the calibration is for 300x180 images, the frames are 150x90: K scaled by 0.5" in caplog.text
    from savo.io.kitti import intrinsics_from_calib

    K = intrinsics_from_calib(out / "calib.txt")  # at the native size 150x90, the depth maps'
    assert K[0, 0] == pytest.approx(120.0, rel=1e-6)
    # Another aspect ratio: an error naming the file.
    crop = _raw_calib(tmp_path / "crop.txt", (300, 100), (240.0, 240.0, 149.5, 49.5))
    rc, err = _infer(capsys, tiny_ckpt, folder, tmp_path / "out2", "--calib", crop)
    assert rc == 2 and "is the calibration of 300x100 images, the frames are 150x90" in user_error(err, crop)
    # No stated size, principal point outside the frames: an error naming the file.
    big = tmp_path / "big.txt"
    big.write_text("P2: 700 0 600 0 0 700 180 0 0 0 1 0\n")
    rc, err = _infer(capsys, tiny_ckpt, folder, tmp_path / "out3", "--calib", big)
    assert rc == 2 and "lies outside the 150x90 frames: a calibration for another image size" in user_error(err, big)


def test_real_kitti_raw_calib_on_odometry_frames_is_rescaled_with_a_warning(tiny_ckpt, kitti_data, tmp_path, capsys, caplog):
    """The real KITTI raw calib_cam_to_cam.txt states 1242x375 (S_rect_02); the odometry
    frames of seq 06 are 1226x370, the same shape within 1 %: K is scaled, and the warning
    says so (the user may have meant the odometry calib.txt, which states no size)."""
    seq = kitti_data / "kitti_odometry" / "sequences" / "06"
    folder = tmp_path / "in"
    folder.mkdir()
    for f in sorted((seq / "image_0").glob("*.png"))[:3]:
        (folder / f.name).symlink_to(f)
    calib = kitti_data / "kitti_raw_calib" / "2011_09_26" / "calib_cam_to_cam.txt"
    rc, err = _infer(capsys, tiny_ckpt, folder, tmp_path / "out", "--calib", calib)
    assert rc == 0, err
    assert "the calibration is for 1242x375 images, the frames are 1226x370: K scaled by 0.9871" in caplog.text
    # The odometry calib.txt of the same frames states no image size: used as it is, no warning.
    caplog.clear()
    assert _infer(capsys, tiny_ckpt, folder, tmp_path / "out2", "--calib", seq / "calib.txt")[0] == 0
    assert "the calibration is for" not in caplog.text


def test_no_refinement_repeats_the_online_trajectory_and_resume_checks_it(tiny_ckpt, long_folder, tmp_path, capsys):
    """--no-refinement: trajectory_refined_kitti.txt holds the online poses line for line;
    a run resumed with the other setting is an error naming it."""
    out = tmp_path / "plain"
    rc, err = _infer(capsys, tiny_ckpt, long_folder, out, "--fx", "80", "--max-frames", "12", "--no-refinement")
    assert rc == 0, err
    online, refined = read_kitti_poses(out / "trajectory_kitti.txt"), read_kitti_poses(out / "trajectory_refined_kitti.txt")
    assert len(online) == len(refined) == 12
    np.testing.assert_allclose(refined, online, atol=1e-9)
    rc, err = _infer(capsys, tiny_ckpt, long_folder, out, "--fx", "80", "--resume")
    assert rc == 2 and "refine False -> True" in user_error(err, "--resume")
