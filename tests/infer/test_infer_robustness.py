"""``savo infer`` / ``export`` / ``eval-depth --checkpoint`` with damaged checkpoints, inputs
that are not what they claim and arguments out of range (issue 13): one ``savo: error:``
line naming the file or the flag, exit 2, no traceback; nothing written before is lost."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from infer_fixtures import TINY, make_checkpoint, scene_frames, write_folder
from robustness_helpers import temporaries, user_error
from savo.cli.main import main


def _run(capsys, *args) -> tuple[int, str]:
    rc = main([str(a) for a in args])
    _, err = capsys.readouterr()
    return rc, err


def _infer(capsys, ckpt, inp, out, *extra) -> tuple[int, str]:
    return _run(capsys, "infer", "--quiet", "--checkpoint", ckpt, "--input", inp, "--out", out, *extra)


@pytest.fixture
def folder(tmp_path):
    return write_folder(tmp_path / "in", scene_frames(3))


# ------------------------------------------------------------------ damaged checkpoints
@pytest.fixture
def damaged(tiny_ckpt, tmp_path):
    data = tiny_ckpt.read_bytes()
    (tmp_path / "truncated.pt").write_bytes(data[: len(data) // 2])
    (tmp_path / "empty.pt").write_bytes(b"")
    return {"truncated.pt": "corrupt or truncated checkpoint", "empty.pt": "the file is empty (0 bytes"}


@pytest.mark.parametrize("name", ["truncated.pt", "empty.pt"])
def test_damaged_checkpoint_for_infer_export_and_eval_depth(name, damaged, folder, tmp_path, capsys):
    ckpt = tmp_path / name
    rc, err = _infer(capsys, ckpt, folder, tmp_path / "out")
    assert rc == 2 and damaged[name] in user_error(err, ckpt)
    assert not (tmp_path / "out").exists()
    rc, err = _run(capsys, "export", "--checkpoint", ckpt, "--format", "torchscript", "--out", tmp_path / "m.pt")
    assert rc == 2 and damaged[name] in user_error(err, ckpt)
    # eval-depth reads the checkpoint before any ground-truth work (here there is none to find).
    rc, err = _run(capsys, "eval-depth", "--checkpoint", ckpt, "--data-root", tmp_path / "kitti", "--gt-npz", tmp_path / "gt.npz")
    assert rc == 2 and damaged[name] in user_error(err, ckpt)


def test_checkpoint_of_another_architecture(tmp_path, folder, capsys):
    """Weights that do not fit the networks the stored config describes (another architecture,
    or a savo whose networks changed) name the file and the first tensors that do not fit."""
    from savo.config import load_config
    from savo.models.sequence_model import SequenceModel
    from savo.train.checkpoint import load_checkpoint, save_checkpoint

    ckpt = make_checkpoint(tmp_path / "a.pt")
    state = load_checkpoint(ckpt)
    wider = load_config("cpu", [*TINY, "model.encoder_channels=[8,8,16,16,16,32]"])
    state["model"] = {k: v for k, v in SequenceModel.from_config(wider).state_dict().items() if not k.startswith("discriminator.")}
    save_checkpoint(tmp_path / "other.pt", state)
    rc, err = _infer(capsys, tmp_path / "other.pt", folder, tmp_path / "out")
    line = user_error(err, tmp_path / "other.pt")
    assert rc == 2 and "weights do not match the model its config describes" in line and "of another shape" in line
    rc, err = _run(capsys, "export", "--checkpoint", tmp_path / "other.pt", "--format", "torchscript", "--out", tmp_path / "m.pt")
    assert rc == 2 and "another architecture" in user_error(err, "other.pt")


def test_checkpoint_of_a_newer_format_version(tiny_ckpt, tmp_path, folder, capsys):
    from savo.train.checkpoint import load_checkpoint

    state = load_checkpoint(tiny_ckpt)
    state["format"] = "savo-checkpoint/2"
    state["savo_version"] = "9.0.0"
    torch.save(state, tmp_path / "newer.pt")
    rc, err = _infer(capsys, tmp_path / "newer.pt", folder, tmp_path / "out")
    line = user_error(err, "newer.pt")
    assert rc == 2 and "written by a newer savo (9.0.0)" in line and "upgrade savo" in line


class _Payload:  # a pickled object: the safe loader must refuse it, never run it
    pass


def test_checkpoint_with_pickled_code_is_refused(tmp_path, folder, capsys):
    torch.save({"format": "savo-checkpoint/1", "step": 1, "config": {}, "model": {}, "x": _Payload()}, tmp_path / "evil.pt")
    rc, err = _infer(capsys, tmp_path / "evil.pt", folder, tmp_path / "out")
    assert rc == 2 and "pickled Python objects" in user_error(err, "evil.pt")


# ------------------------------------------------------------------ inputs that are not what they claim
def test_text_file_named_mp4_and_video_without_frames(tiny_ckpt, tmp_path, capsys):
    fake = tmp_path / "drive.mp4"
    fake.write_text("this is not a video\n")
    rc, err = _infer(capsys, tiny_ckpt, fake, tmp_path / "out")
    assert rc == 2 and "a text file, not a video" in user_error(err, fake)
    empty = tmp_path / "empty.avi"
    cv2.VideoWriter(str(empty), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (96, 64)).release()  # a header, no frame
    rc, err = _infer(capsys, tiny_ckpt, empty, tmp_path / "out")
    assert rc == 2 and "video holds no frames" in user_error(err, empty)
    zero = tmp_path / "zero.mp4"
    zero.write_bytes(b"")
    rc, err = _infer(capsys, tiny_ckpt, zero, tmp_path / "out")
    assert rc == 2 and "empty file" in user_error(err, zero)
    assert not (tmp_path / "out").exists()


def test_folder_with_mixed_sizes_or_mixed_colour_and_grey(tiny_ckpt, tmp_path, capsys):
    frames = scene_frames(4)
    mixed = write_folder(tmp_path / "sizes", frames)
    cv2.imwrite(str(mixed / "000002.png"), cv2.resize(frames[2], (100, 60)))
    rc, err = _infer(capsys, tiny_ckpt, mixed, tmp_path / "out1")
    assert rc == 2 and "is 100x60 but the stream started at 150x90" in user_error(err, mixed / "000002.png")
    assert (tmp_path / "out1" / "depth" / "000001.png").is_file()  # what was written before stays

    grey = write_folder(tmp_path / "grey", frames)
    cv2.imwrite(str(grey / "000001.png"), cv2.cvtColor(frames[1], cv2.COLOR_RGB2GRAY))
    rc, err = _infer(capsys, tiny_ckpt, grey, tmp_path / "out2")
    line = user_error(err, grey / "000001.png")
    assert rc == 2 and "grey image in a stream that started with colour ones (000000.png)" in line
    # All grey is fine (KITTI odometry image_0): replicated to three channels.
    all_grey = tmp_path / "all_grey"
    all_grey.mkdir()
    for i, f in enumerate(frames):
        cv2.imwrite(str(all_grey / f"{i:06d}.png"), cv2.cvtColor(f, cv2.COLOR_RGB2GRAY))
    rc, err = _infer(capsys, tiny_ckpt, all_grey, tmp_path / "out3", "--no-plot")
    assert rc == 0, err


def test_16_bit_png_frames_are_read_scaled_to_8_bits(tiny_ckpt, tmp_path, capsys):
    from savo.io.kitti import read_image

    frames = scene_frames(3)
    folder = tmp_path / "sixteen"
    folder.mkdir()
    for i, f in enumerate(frames):
        cv2.imwrite(str(folder / f"{i:06d}.png"), f[:, :, ::-1].astype(np.uint16) * 257)
    assert read_image(folder / "000000.png").dtype == np.uint8
    np.testing.assert_array_equal(read_image(folder / "000000.png"), frames[0])  # v * 257 / 256 -> v
    rc, err = _infer(capsys, tiny_ckpt, folder, tmp_path / "out", "--no-plot")
    assert rc == 0, err


@pytest.mark.parametrize(
    "text, message",
    [
        ("P1: 1 0 0 0 0 1 0 0 0 0 1 0\n", "no P2 / P_rect_02 (colour camera) and no P0 / P_rect_00 line"),
        ("P2: 700 0 300 0 0 700 100 0 0 0 1\n", "P2 must have 12 numbers (3x4), got 11"),
        ("P2: 700 0 300\nP0: 700 0 300 0 0 700 100 0 0 0 1 0\n", "P2 must have 12 numbers (3x4), got 3"),
        ("700 0 300 0 700 100 0 0\n", "expected 9 numbers (a 3x3 K) or 12 (a 3x4 P), found 8"),
    ],
)
def test_bad_calib_files(text, message, tiny_ckpt, folder, tmp_path, capsys):
    calib = tmp_path / "calib.txt"
    calib.write_text(text)
    rc, err = _infer(capsys, tiny_ckpt, folder, tmp_path / "out", "--calib", calib)
    assert rc == 2 and message in user_error(err, calib)


# ------------------------------------------------------------------ arguments out of range
@pytest.mark.parametrize(
    "args, message",
    [
        (["--scale", "0"], "--scale must be a positive number, got 0.0"),
        (["--scale", "-2"], "--scale must be a positive number, got -2.0"),
        (["--lstm-window", "0"], "--lstm-window must be at least 1"),
        (["--max-frames", "0"], "--max-frames must be at least 1, got 0"),
        (["--max-frames", "-3"], "--max-frames must be at least 1, got -3"),
        (["--fps", "0"], "--fps must be a positive number"),
        (["--max-seconds", "0"], "--max-seconds must be a positive number, got 0.0"),
        (["--read-timeout", "-1"], "--read-timeout must be a positive number of seconds, got -1.0"),
    ],
)
def test_infer_arguments_out_of_range(args, message, tiny_ckpt, folder, tmp_path, capsys):
    rc, err = _infer(capsys, tiny_ckpt, folder, tmp_path / "out", *args)
    assert rc == 2 and message in user_error(err)
    assert not (tmp_path / "out").exists()


def test_out_is_an_existing_file_and_cuda_without_cuda(tiny_ckpt, folder, tmp_path, capsys, monkeypatch):
    existing = tmp_path / "results.txt"
    existing.write_text("mine")
    rc, err = _infer(capsys, tiny_ckpt, folder, existing)
    assert rc == 2 and "output path exists and is not a folder" in user_error(err, existing)
    assert existing.read_text() == "mine"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    rc, err = _infer(capsys, tiny_ckpt, folder, tmp_path / "out", "--device", "cuda")
    assert rc == 2 and "--device: device 'cuda' requested but CUDA is not available" in user_error(err)
    rc, err = _run(capsys, "eval-depth", "--checkpoint", tiny_ckpt, "--data-root", tmp_path, "--gt-npz", tmp_path / "x.npz",
                   "--device", "cuda:1")
    assert rc == 2 and "CUDA is not available" in user_error(err)


def test_export_out_that_is_a_folder(tiny_ckpt, tmp_path, capsys):
    (tmp_path / "models").mkdir()
    rc, err = _run(capsys, "export", "--checkpoint", tiny_ckpt, "--format", "torchscript", "--out", tmp_path / "models")
    assert rc == 2 and "--out must be a file name, not a folder" in user_error(err, tmp_path / "models")


def test_full_disk_while_appending_the_trajectory_keeps_the_lines_before(tiny_ckpt, folder, tmp_path, capsys, monkeypatch):
    """The trajectory is appended line by line as the frames finish (issue 41): a disk that
    fills mid-line is an error naming the file; the frames before stay whole, the torn tail
    is cut away by --resume, which carries on once there is space."""
    import os

    from savo.io.poses import read_kitti_poses

    out = tmp_path / "out"
    real_write, budget = os.write, {"left": 250}  # one KITTI line (about 190 bytes) and a torn one

    def write(fd, data):
        if os.readlink(f"/proc/self/fd/{fd}").endswith("trajectory_kitti.txt"):
            data = bytes(data)[: budget["left"]]
            budget["left"] -= len(data)
            return real_write(fd, data) if data else 0
        return real_write(fd, data)

    monkeypatch.setattr(os, "write", write)
    rc, err = _infer(capsys, tiny_ckpt, folder, out, "--no-plot")
    assert rc == 2 and "No space left on device" in user_error(err, out / "trajectory_kitti.txt")
    assert "the lines before it are kept" in err
    text = (out / "trajectory_kitti.txt").read_bytes()
    assert text.count(b"\n") == 1 and not text.endswith(b"\n")  # one whole line, then the torn one
    monkeypatch.setattr(os, "write", real_write)
    rc, err = _infer(capsys, tiny_ckpt, folder, out, "--no-plot", "--resume")
    assert rc == 0, err
    assert read_kitti_poses(out / "trajectory_kitti.txt").shape == (3, 4, 4)
    assert temporaries(out) == []
