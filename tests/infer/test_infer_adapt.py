"""``savo adapt`` (savo.infer.adapt): a few self-supervised steps on one real KITTI clip, then
inference over it; one-line errors."""

from __future__ import annotations

import json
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


def _kitti_clip(kitti_data: Path, folder: Path) -> Path:
    """The first FRAMES grey frames of KITTI odometry seq 07 resized to SMALL_HW, and their K
    as 9 numbers, in a folder of their own (no poses anywhere near)."""
    import cv2

    from savo.geometry import resize_intrinsics
    from savo.io.kitti import intrinsics_from_calib

    seq = kitti_data / "kitti_odometry" / "sequences" / "07"
    frames = folder / "frames"
    frames.mkdir(parents=True)
    h, w = SMALL_HW
    for i in range(FRAMES):
        grey = cv2.imread(str(seq / "image_0" / f"{i:06d}.png"), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(frames / f"{i:06d}.png"), cv2.resize(grey, (w, h), interpolation=cv2.INTER_AREA))
    K = resize_intrinsics(intrinsics_from_calib(seq / "calib.txt", "image_0"), (370, 1226), SMALL_HW)
    (folder / "K.txt").write_text("\n".join(" ".join(f"{v:.9g}" for v in row) for row in K) + "\n")
    return frames


@pytest.fixture(scope="module")
def adapted(kitti_data, tmp_path_factory):
    """An untrained TINY checkpoint (a 0-step savo train), adapted STEPS steps on the clip
    (with the real default weights, OUT holds the same files)."""
    import torch

    root = tmp_path_factory.mktemp("adapt")
    frames = _kitti_clip(kitti_data, root)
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
        with pytest.MonkeyPatch.context() as mp:
            # No ground truth is read: anything that reads poses or depth maps fails the run.
            import savo.io.kitti
            import savo.io.poses

            def no_gt(*args, **kwargs):
                raise AssertionError(f"savo adapt read ground truth: {args}")

            for name in ("read_kitti_poses", "read_trajectory", "read_tum"):
                if hasattr(savo.io.poses, name):
                    mp.setattr(savo.io.poses, name, no_gt)
            mp.setattr(savo.io.kitti, "read_depth_png", no_gt)
            rc, stdout, err = _savo_in(
                capsys, "adapt", "--quiet", "--input", frames, "--out", out, "--calib", calib, "--checkpoint", init,
                "--minutes", "3", "--max-steps", STEPS, "--seed", "0",
            )
        assert rc == 0, err
    finally:
        torch.set_num_threads(threads)
    return {"root": root, "frames": frames, "calib": calib, "init": init, "out": out, "stdout": stdout}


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
    from evo.tools import file_interface

    from savo.io.kitti import read_depth_png
    from savo.train.checkpoint import load_checkpoint

    out = adapted["out"]
    for name in ("trajectory_kitti.txt", "trajectory_tum.txt", "trajectory_top.png", "calib.txt", "summary.json",
                 "config.yaml", "metrics.jsonl", "checkpoints/last.pt"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert sorted(p.name for p in (out / "depth").iterdir()) == [f"{i:06d}.png" for i in range(FRAMES)]
    assert len(list((out / "depth_color").iterdir())) == FRAMES
    assert read_depth_png(out / "depth" / "000000.png").shape == (64, 96)
    assert list((out / "tb").glob("events.out.tfevents.*"))
    kitti = file_interface.read_kitti_poses_file(str(out / "trajectory_kitti.txt"))
    tum = file_interface.read_tum_trajectory_file(str(out / "trajectory_tum.txt"))
    assert len(kitti.poses_se3) == len(tum.poses_se3) == FRAMES

    ckpt = load_checkpoint(out / "checkpoints" / "last.pt")
    assert ckpt["step"] == STEPS and ckpt["config"]["data"]["kind"] == "folder"
    assert ckpt["config"]["data"]["root"] == str(adapted["frames"].resolve())
    records = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records if "ap" in r] == list(range(1, STEPS + 1))

    summary = json.loads((out / "summary.json").read_text())
    a = summary["adapt"]
    assert a["steps"] == STEPS and a["stopped_by"] == "max_steps" and a["minutes_budget"] == 3.0
    assert a["adapted_checkpoint"] == "checkpoints/last.pt" and a["initial_checkpoint"] == str(adapted["init"])
    assert a["device"] == "cpu" and a["ground_truth"] == "none read" and a["data_kind"] == "folder"
    assert summary["frames"] == FRAMES and summary["native_size"] == list(SMALL_HW)
    assert summary["checkpoint"] == str(out / "checkpoints" / "last.pt")
    assert summary["config"] == str((out / "config.yaml").resolve())
    assert not list(out.rglob(".*.tmp"))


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


def test_adapting_changes_the_trajectory(adapted, tmp_path, capsys):
    from savo.io.poses import read_kitti_poses

    rc, _, err = _savo(
        capsys, "infer", "--quiet", "--checkpoint", adapted["init"], "--input", adapted["frames"], "--out", tmp_path / "o",
        "--calib", adapted["calib"], "--no-colormap", "--no-plot",
    )
    assert rc == 0, err
    before = read_kitti_poses(tmp_path / "o" / "trajectory_kitti.txt")
    after = read_kitti_poses(adapted["out"] / "trajectory_kitti.txt")
    assert before.shape == after.shape == (FRAMES, 4, 4)
    assert np.abs(after[:, :3, 3] - before[:, :3, 3]).max() > 1e-4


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
    assert "needs the camera intrinsics" in _error(capsys, *base, "--input", clip)
    assert "not both" in _error(capsys, *base, "--input", clip, "--fx", "100", "--calib", bad)
    assert "--max-steps must be at least 1" in _error(capsys, *base, "--input", clip, "--fx", "100", "--max-steps", "0")
    assert "cannot be overridden" in _error(capsys, *base, "--input", clip, "--fx", "100", "model.code_dim=8")
    assert "no such checkpoint" in _error(capsys, "--checkpoint", tmp_path / "x.pt", "--out", out, "--input", clip, "--fx", "100")
    short = write_folder(tmp_path / "short", scene_frames(4))
    assert "has no clip" in _error(capsys, *base, "--input", short, "--fx", "100", "data.num_workers=0")
    assert not (out / "checkpoints").exists()


def test_adapt_a_video_with_the_default_weights(monkeypatch, tiny_ckpt, tmp_path, capsys):
    """A colour video (data.kind=video), the shipped weights when --checkpoint is left out."""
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
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["adapt"]["initial_checkpoint"] == str(tiny_ckpt) and summary["adapt"]["data_kind"] == "video"
    assert summary["frames"] == FRAMES and summary["input_kind"] == "video" and summary["fps"] == 25.0
    # A second adaptation into the same folder is refused, before any work.
    assert "already holds an adaptation" in _error(capsys, "--input", video, "--out", tmp_path / "o", "--fx", "100")
