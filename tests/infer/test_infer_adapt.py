"""``savo adapt`` (savo.infer.adapt): a few self-supervised steps on one real KITTI clip, then
inference over it; one-line errors."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from infer_fixtures import TINY, scene_frames, write_folder
from savo.cli.main import main

FRAMES = 11  # < two clips of 5 + 1: every frame trains and measures
STEPS = 12
# Group normalisation: an untrained checkpoint's BatchNorm running statistics are 0 / 1 and
# move with momentum 0.1, so after a dozen steps eval-mode outputs would show half-updated
# statistics more than learning (a trained checkpoint has settled ones).
GROUP_NORM = ["model.pose_norm=group", "model.flow_norm=group", "model.depth_norm=group"]
SMALL_HW = (92, 306)  # a quarter of KITTI's 370x1226


def _savo(capsys, *args) -> tuple[int, str, str]:
    rc = main([*map(str, args)])
    out, err = capsys.readouterr()
    return rc, out, err


def _kitti_clip(kitti_data: Path, folder: Path) -> tuple[Path, list[Path]]:
    """The first FRAMES grey frames of KITTI odometry seq 07 resized to SMALL_HW, and their K
    as 9 numbers, laid out as KITTI odometry / savo synth lay out a sequence, with ground
    truth where those readers look for it: ``poses/07.txt`` (the real poses of the frames)
    and ``sequences/07/depth/%06d.png`` (KITTI depth PNGs). Returns the frames folder and
    the ground-truth folders (these two and the real data's poses folder)."""
    import cv2

    from savo.geometry import resize_intrinsics
    from savo.io.kitti import intrinsics_from_calib, write_depth_png

    seq = kitti_data / "kitti_odometry" / "sequences" / "07"
    frames = folder / "sequences" / "07" / "image_0"
    frames.mkdir(parents=True)
    depth = folder / "sequences" / "07" / "depth"
    depth.mkdir()
    h, w = SMALL_HW
    for i in range(FRAMES):
        grey = cv2.imread(str(seq / "image_0" / f"{i:06d}.png"), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(frames / f"{i:06d}.png"), cv2.resize(grey, (w, h), interpolation=cv2.INTER_AREA))
        write_depth_png(depth / f"{i:06d}.png", np.full(SMALL_HW, 10.0, dtype=np.float32))
    K = resize_intrinsics(intrinsics_from_calib(seq / "calib.txt", "image_0"), (370, 1226), SMALL_HW)
    (folder / "K.txt").write_text("\n".join(" ".join(f"{v:.9g}" for v in row) for row in K) + "\n")
    poses = folder / "poses"
    poses.mkdir()
    real_poses = kitti_data / "kitti_odometry" / "poses"
    (poses / "07.txt").write_text("".join((real_poses / "07.txt").read_text().splitlines(keepends=True)[:FRAMES]))
    return frames, [poses, depth, real_poses]


class _GroundTruthGuard:
    """While active, refuses and records every opening of a file under the ground-truth
    folders, by any route: Python's ``open`` audit event (raised by ``open``/``io.open``/
    ``os.open`` and so by everything built on them: pathlib, ``numpy.fromfile``/``loadtxt``/
    ``load``, ``PIL.Image.open``, ``torch.load``, every savo reader whichever module it was
    imported into) and OpenCV's readers, which open files in C++ where Python does not see
    them. The record is checked after the run, so a reader that swallows the error is still
    caught. The run must stay in this process (``data.num_workers=0``): forked workers would
    inherit the hook, spawned ones would not."""

    active: _GroundTruthGuard | None = None
    _installed = False

    def __init__(self, folders: list[Path]):
        self.folders = [os.path.realpath(f) for f in folders]
        self.opened: list[str] = []

    def check(self, path) -> None:
        if isinstance(path, int):
            return  # a file descriptor: its opening was checked
        try:
            real = os.path.realpath(os.fsdecode(path))
        except TypeError:
            return
        if any(real == f or real.startswith(f + os.sep) for f in self.folders):
            self.opened.append(real)
            raise AssertionError(f"savo adapt opened ground truth: {real}")

    @staticmethod
    def _audit(event: str, args: tuple) -> None:
        guard = _GroundTruthGuard.active
        if guard is not None and event == "open":
            _GroundTruthGuard.active = None  # realpath must not re-enter
            try:
                guard.check(args[0])
            finally:
                _GroundTruthGuard.active = guard

    def __enter__(self) -> _GroundTruthGuard:
        import cv2

        if not _GroundTruthGuard._installed:  # an audit hook cannot be removed: one for the session
            sys.addaudithook(_GroundTruthGuard._audit)
            _GroundTruthGuard._installed = True
        self._mp = pytest.MonkeyPatch()
        for name in ("imread", "imreadmulti", "VideoCapture"):
            original = getattr(cv2, name)

            def checked(path, *args, _original=original, **kwargs):
                self.check(path)
                return _original(path, *args, **kwargs)

            self._mp.setattr(cv2, name, checked)
        _GroundTruthGuard.active = self
        return self

    def __exit__(self, *exc) -> None:
        _GroundTruthGuard.active = None
        self._mp.undo()


@pytest.fixture(scope="module")
def adapted(kitti_data, tmp_path_factory):
    """An untrained TINY checkpoint (a 0-step savo train), adapted STEPS steps on the clip
    (with the real default weights, OUT holds the same files)."""
    import torch

    root = tmp_path_factory.mktemp("adapt")
    frames, ground_truth = _kitti_clip(kitti_data, root)
    calib = root / "K.txt"
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    capsys = _Capture()
    try:
        rc, _, err = _savo_in(
            capsys, "train", "--config", "cpu", *TINY, *GROUP_NORM, "data.num_workers=0", "data.kind=folder", f"data.root={frames}",
            f"data.calib={calib}", "--max-steps", "0", "--out", root / "init",
        )
        assert rc == 0, err
        init = root / "init" / "checkpoints" / "last.pt"
        out = root / "out"
        with _GroundTruthGuard(ground_truth) as guard:
            rc, stdout, err = _savo_in(
                capsys, "adapt", "--quiet", "--input", frames, "--out", out, "--calib", calib, "--checkpoint", init,
                "--minutes", "3", "--max-steps", STEPS, "--seed", "0",
            )
        assert not guard.opened, f"savo adapt opened ground truth: {guard.opened}"
        assert rc == 0, err
    finally:
        torch.set_num_threads(threads)
    return {"root": root, "frames": frames, "calib": calib, "init": init, "out": out, "stdout": stdout,
            "ground_truth": ground_truth}


class _Capture:
    """capsys for a module-scoped fixture: main() runs with stdout and stderr redirected."""

    def __init__(self):
        import io

        self.out, self.err = io.StringIO(), io.StringIO()

    def readouterr(self) -> tuple[str, str]:
        out, err = self.out.getvalue(), self.err.getvalue()
        self.out.seek(0), self.out.truncate(), self.err.seek(0), self.err.truncate()
        return out, err


def _savo_in(capture: _Capture, *args) -> tuple[int, str, str]:
    import contextlib

    with contextlib.redirect_stdout(capture.out), contextlib.redirect_stderr(capture.err):
        rc = main([*map(str, args)])
    return (rc, *capture.readouterr())


def test_adapt_writes_every_output(adapted):
    from savo.io.kitti import read_depth_png
    from savo.io.poses import read_kitti_poses, read_trajectory
    from savo.train.checkpoint import load_checkpoint

    out = adapted["out"]
    for name in ("trajectory_kitti.txt", "trajectory_tum.txt", "trajectory_top.png", "calib.txt", "summary.json",
                 "config.yaml", "metrics.jsonl", "checkpoints/last.pt"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert sorted(p.name for p in (out / "depth").iterdir()) == [f"{i:06d}.png" for i in range(FRAMES)]
    assert len(list((out / "depth_color").iterdir())) == FRAMES
    assert read_depth_png(out / "depth" / "000000.png").shape == SMALL_HW  # the input's native size
    assert list((out / "tb").glob("events.out.tfevents.*"))
    kitti = read_kitti_poses(out / "trajectory_kitti.txt")
    tum = read_trajectory(out / "trajectory_tum.txt")
    assert tum.format == "tum" and kitti.shape == tum.poses.shape == (FRAMES, 4, 4)
    np.testing.assert_allclose(tum.poses, kitti, atol=1e-6)

    ckpt = load_checkpoint(out / "checkpoints" / "last.pt")
    assert ckpt["step"] == STEPS and ckpt["config"]["data"]["kind"] == "folder"
    assert ckpt["config"]["data"]["root"] == str(adapted["frames"].resolve())
    # The run stayed in this process, where the ground-truth guard watched every file opened.
    assert ckpt["config"]["data"]["num_workers"] == 0
    records = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records if "ap" in r] == list(range(1, STEPS + 1))

    summary = json.loads((out / "summary.json").read_text())
    a = summary["adapt"]
    assert a["steps"] == STEPS and a["stopped_by"] == "max_steps" and a["minutes_budget"] == 3.0
    assert a["adapted_checkpoint"] == "checkpoints/last.pt" and a["initial_checkpoint"] == str(adapted["init"])
    assert a["device"] == "cpu" and a["data_kind"] == "folder"
    # the networks against the geometry on the held-out frames, before and after: figures, never NaN
    g = a["geometry"]
    assert g["measured_on"] == a["photometric"]["measured_on"]  # this clip is too short to hold frames out: all
    for rec in (g["before"], g["after"]):
        assert rec["frames"] == FRAMES and 0 < rec["steps"] < rec["frames"]
        assert all(rec[k] is None or (np.isfinite(rec[k]) and rec[k] >= 0)
                   for k in ("rotation_deg", "translation_direction_deg", "depth_log_l1"))
    assert summary["frames"] == FRAMES and summary["native_size"] == list(SMALL_HW)
    assert summary["checkpoint"] == str(out / "checkpoints" / "last.pt")
    assert summary["config"] == str((out / "config.yaml").resolve())
    assert not list(out.rglob(".*.tmp"))


def test_adapt_trajectories_read_in_evo(adapted):
    """evo (the reference trajectory tool) reads both trajectory files as savo wrote them."""
    file_interface = pytest.importorskip(
        "evo.tools.file_interface", reason="evo (a dev dependency: pip install -e '.[dev]') is not installed"
    )
    from savo.io.poses import read_kitti_poses

    out = adapted["out"]
    ours = read_kitti_poses(out / "trajectory_kitti.txt")
    kitti = file_interface.read_kitti_poses_file(str(out / "trajectory_kitti.txt"))
    tum = file_interface.read_tum_trajectory_file(str(out / "trajectory_tum.txt"))
    assert len(kitti.poses_se3) == len(tum.poses_se3) == FRAMES
    np.testing.assert_allclose(np.stack(kitti.poses_se3), ours, atol=1e-6)
    np.testing.assert_allclose(np.stack(tum.poses_se3), ours, atol=1e-6)


def test_adapting_lowers_the_photometric_error_on_the_same_frames(adapted):
    """Measured by savo adapt, and again here, the same way, with both checkpoints."""
    from savo.config import load_config
    from savo.data.factory import build_dataset
    from savo.infer.adapt import photometric_error
    from savo.train.checkpoint import load_model

    pho = json.loads((adapted["out"] / "summary.json").read_text())["adapt"]["photometric"]
    assert pho["measured_on"].startswith("all frames")
    assert pho["after"]["error"] < pho["before"]["error"], pho
    assert pho["before"]["clips"] == pho["after"]["clips"] > 0

    cfg = load_config(adapted["out"] / "config.yaml")
    clips = build_dataset(cfg, split="val")
    before = photometric_error(load_model(adapted["init"])[0], cfg, clips, "cpu")
    after = photometric_error(load_model(adapted["out"] / "checkpoints" / "last.pt")[0], cfg, clips, "cpu")
    assert after["error"] < before["error"]
    assert before == pytest.approx(pho["before"], rel=1e-5) and after == pytest.approx(pho["after"], rel=1e-5)
    assert set(before) == {"error", "l1", "ssim", "ap_masked", "clips"}
    line = adapted["stdout"].strip()
    assert line.startswith(f"adapted {STEPS} steps in ") and "on cpu: photometric error " in line
    assert f"{pho['before']['error']:.4f} -> {pho['after']['error']:.4f} on all frames" in line and f"{FRAMES} frames -> " in line


#: How much worse than the unadapted checkpoint's an adapted error may be (a measured one
#: moves by up to a few per cent between torch builds and thread counts).
ADAPT_MARGIN = 0.10


def _pose_errors(gt: np.ndarray, path: Path) -> dict[str, float]:
    """Snippet ATE (5 frames, a least-squares scale each), its rotation error in degrees, and
    the drive's ATE (one scale) of a trajectory file against seq 07's ground truth."""
    from savo.eval.pose_metrics import evaluate_pose
    from savo.io.poses import Trajectory, read_kitti_poses

    poses = read_kitti_poses(path)
    assert poses.shape == (FRAMES, 4, 4)
    idx = np.arange(FRAMES)
    snippet = evaluate_pose(Trajectory(gt, idx), Trajectory(poses, idx), "snippet", snippet_length=5)
    drive = evaluate_pose(Trajectory(gt, idx), Trajectory(poses, idx), "kitti")
    return {"ate": snippet["ate_mean"], "re_deg": snippet["re_mean_deg"], "drive_ate": drive["ate"]}


def test_adapting_does_not_worsen_the_pose_on_seq_07(adapted, kitti_data, tmp_path, capsys):
    """Against seq 07's ground truth of the clip's frames (read here, never by savo adapt).

    The network's own pose (``--pose network``): the untrained checkpoint's translation has
    no preferred direction, and a dozen steps of view synthesis on a forward drive steer it
    forwards: snippet ATE 0.0939 -> 0.0887 (measured, seed 0, 1 thread). Its rotation
    cannot be held to the unadapted one's: the untrained network's yaw, a nearly constant
    -0.35 degrees a frame, happens to match the turn these frames begin (-0.37 to -1.3
    degrees a frame), so it scores 0.75 degrees a snippet by chance; 12 steps on 11 frames
    move it to -0.15 (1.09 degrees a snippet). It is held instead to predicting no rotation
    at all (1.38 degrees a snippet on these frames).

    The trajectory savo adapt writes (the default geometric pose: the rotation and direction
    from the essential matrix, the step length from the adapted depth) must stay as good:
    snippet ATE 0.0223 -> 0.0223, drive ATE 0.0493 -> 0.0490 (measured). That half guards
    what savo adapt's inference is given (the pose options, the intrinsics), not the
    learning: with the training's gradient reversed, the network's snippet ATE went to
    0.1107 (over the bound) while the written trajectory's errors moved by under 0.1 %.

    Bound: adapted <= unadapted * (1 + ADAPT_MARGIN) on each, and the network's rotation
    error below the zero-rotation one's.
    """
    from savo.io.poses import read_kitti_poses

    gt = read_kitti_poses(kitti_data / "kitti_odometry" / "poses" / "07.txt")[:FRAMES]
    runs = {  # the written trajectory is savo adapt's inference, on the fine flow: so is the one before
        "network before": (adapted["init"], "network", ()),
        "network after": (adapted["out"] / "checkpoints" / "last.pt", "network", ()),
        "written before": (adapted["init"], "geometric", ("--fine-flow",)),
    }
    errors = {}
    for name, (checkpoint, pose, extra) in runs.items():
        out = tmp_path / name.replace(" ", "_")
        rc, _, err = _savo(
            capsys, "infer", "--quiet", "--checkpoint", checkpoint, "--input", adapted["frames"], "--out", out,
            "--calib", adapted["calib"], "--no-colormap", "--no-plot", "--pose", pose, *extra,
        )
        assert rc == 0, err
        errors[name] = _pose_errors(gt, out / "trajectory_kitti.txt")
    errors["written after"] = _pose_errors(gt, adapted["out"] / "trajectory_kitti.txt")
    still = np.tile(np.eye(4), (FRAMES, 1, 1))
    still[:, 2, 3] = np.arange(FRAMES)  # forward at 1 a frame, no rotation
    np.savetxt(tmp_path / "still.txt", still[:, :3].reshape(FRAMES, 12))
    errors["no rotation"] = _pose_errors(gt, tmp_path / "still.txt")
    before = read_kitti_poses(tmp_path / "network_before" / "trajectory_kitti.txt")
    after = read_kitti_poses(tmp_path / "network_after" / "trajectory_kitti.txt")
    assert np.abs(after[:, :3, 3] - before[:, :3, 3]).max() > 1e-4  # adaptation changed the network's pose

    limit = 1.0 + ADAPT_MARGIN
    assert errors["network after"]["ate"] <= errors["network before"]["ate"] * limit, errors
    assert errors["network after"]["re_deg"] < errors["no rotation"]["re_deg"], errors
    for key in ("ate", "drive_ate"):
        assert errors["written after"][key] <= errors["written before"][key] * limit, (key, errors)


# ---------------------------------------------------------------------------- errors


@pytest.fixture
def clip(tmp_path) -> Path:
    return write_folder(tmp_path / "clip", scene_frames(FRAMES))


def _error(capsys, *args) -> str:
    rc, _, err = _savo(capsys, "adapt", "--quiet", *args)
    assert rc == 2, err
    assert err.startswith("savo: error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_adapt_errors_are_one_line(tiny_ckpt, clip, tmp_path, capsys):
    out = tmp_path / "out"
    base = ["--checkpoint", tiny_ckpt, "--out", out]
    assert "nope: input not found" in _error(capsys, *base, "--input", tmp_path / "nope", "--fx", "100")
    bad = tmp_path / "bad_calib.txt"
    bad.write_text("P2: 1 2 3\n")
    assert "bad_calib.txt" in _error(capsys, *base, "--input", clip, "--calib", bad)
    assert "calibration file (data.calib) not found" in _error(capsys, *base, "--input", clip, "--calib", tmp_path / "none.txt")
    for minutes in ("0", "-2", "nan"):
        assert "--minutes must be a positive number of minutes" in _error(capsys, *base, "--input", clip, "--fx", "100", "--minutes", minutes)
    assert "--fy/--cx/--cy need --fx too" in _error(capsys, *base, "--input", clip, "--cy", "40")
    assert "not both" in _error(capsys, *base, "--input", clip, "--fx", "100", "--calib", bad)
    assert "--max-steps must be at least 1" in _error(capsys, *base, "--input", clip, "--fx", "100", "--max-steps", "0")
    assert "cannot be overridden" in _error(capsys, *base, "--input", clip, "--fx", "100", "model.code_dim=8")
    assert "no such checkpoint" in _error(capsys, "--checkpoint", tmp_path / "x.pt", "--out", out, "--input", clip, "--fx", "100")
    short = write_folder(tmp_path / "short", scene_frames(4))
    assert "has no clip" in _error(capsys, *base, "--input", short, "--fx", "100", "data.num_workers=0")
    assert not (out / "checkpoints").exists()


def test_adapt_a_video_with_the_default_weights(monkeypatch, tiny_ckpt, tmp_path, capsys):
    """A colour video (data.kind=video), the shipped weights when --checkpoint is left out, the
    targets and the inference on the fine flow (savo infer --fine-flow) unless --fast-flow."""
    import cv2

    import savo.weights

    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (150, 90))
    for f in scene_frames(FRAMES):
        writer.write(f[:, :, ::-1])
    writer.release()
    monkeypatch.setattr(savo.weights, "DEFAULT_WEIGHTS", "no_such_weights.pt")
    err = _error(capsys, "--input", video, "--out", tmp_path / "o", "--fx", "100")
    assert "the default weights are not installed" in err and "--checkpoint CKPT" in err

    monkeypatch.setattr(savo.weights, "default_checkpoint", lambda: tiny_ckpt)
    rc, stdout, err = _savo(
        capsys, "adapt", "--quiet", "--input", video, "--out", tmp_path / "o", "--fx", "100", "--max-steps", "1",
        "data.num_workers=0", "train.val_every=0", "--no-colormap", "--no-plot",
    )
    assert rc == 0, err
    assert "adapted 1 steps" in stdout
    assert json.loads((tmp_path / "o" / "stream.json").read_text())["fine_flow"] is True  # the inference took it
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["adapt"]["geometry_targets"]["flow"] == "fine"  # and the targets' pass
    assert summary["adapt"]["initial_checkpoint"] == str(tiny_ckpt) and summary["adapt"]["data_kind"] == "video"
    assert summary["frames"] == FRAMES and summary["input_kind"] == "video" and summary["fps"] == 25.0
    # A second adaptation into the same folder is refused, before any work.
    assert "already holds an adaptation" in _error(capsys, "--input", video, "--out", tmp_path / "o", "--fx", "100")


def test_adapt_without_intrinsics_takes_the_videos_own(clip):
    """No --calib, no --fx: savo adapt estimates the intrinsics from the video before training
    (its views are warped with K), or takes the stated prior, and records which."""
    from savo.infer.adapt import AdaptOptions, _self_calibrated

    opts, record = _self_calibrated(AdaptOptions(input=clip, out="unused", progress=False))
    assert record["source"] in ("estimated", "prior") and record["fx"] == opts.fx > 0
    assert (opts.fy, opts.cx, opts.cy) == (record["fy"], record["cx"], record["cy"])
    if record["source"] == "prior":
        assert record["reason"]  # a prior always says why the video did not show the focal length


def test_adapt_anneals_the_end_of_its_budget_unless_told_otherwise():
    """A checkpoint whose config ends at the full learning rate (the shipped weights' has no
    annealing) is adapted with the last quarter of the budget annealed; an override wins."""
    from savo.infer.adapt import ADAPT_ANNEAL_FRACTION, AdaptOptions, adapt_config

    stored = {"optim": {"anneal_fraction": 0.0}}
    cfg = adapt_config(stored, AdaptOptions(input="clip", out="out"), "folder", "ckpt")
    assert cfg.optim.anneal_fraction == ADAPT_ANNEAL_FRACTION == 0.25
    off = adapt_config(stored, AdaptOptions(input="clip", out="out", overrides=["optim.anneal_fraction=0"]), "folder", "ckpt")
    assert off.optim.anneal_fraction == 0.0
