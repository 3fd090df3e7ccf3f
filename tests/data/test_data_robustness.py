"""Datasets with damaged or misleading files (issue 13): a damaged flow-cache file is
recomputed with a warning; a folder of mixed sizes or mixed colour / grey images, a text
file named ``.mp4``, a video without frames, a calib file without P0/P2 are named by
``savo check-data`` (exit 1) and stop ``savo train`` before it starts (exit 2)."""

from __future__ import annotations

import logging

import cv2
import numpy as np
import pytest

from data_fixtures import make_odometry, odometry_calib_text, panning_frames, write_png
from robustness_helpers import user_error
from savo.cli.main import main
from savo.config import load_config
from savo.data import build_dataset
from savo.data.prepare import prepare_flow_cache
from savo.errors import DataError


def _cache_overrides(root, cache):
    return ["model.use_tc=false", "data.kind=kitti_odometry", f"data.root={root}", f"data.flow_cache={cache}",
            "data.seq_len=3", "data.height=64", "data.width=64", "data.train_sequences=['00']",
            "data.val_sequences=['01']"]


@pytest.mark.parametrize("damage", ["truncated", "empty", "garbage", "other shape"])
def test_damaged_flow_cache_file_is_recomputed_with_a_warning(damage, tmp_path, caplog):
    root = make_odometry(tmp_path / "odo", {"00": 6, "01": 6}, poses=False)
    val = build_dataset(load_config(None, _cache_overrides(root, tmp_path / "flows")), "val")
    first = val[0]["flows"].clone()  # fills the cache
    victim = sorted(val.flow_cache.dir.rglob("*.npy"))[1]
    intact = victim.read_bytes()
    if damage == "truncated":
        victim.write_bytes(intact[: len(intact) // 2])
    elif damage == "empty":
        victim.write_bytes(b"")
    elif damage == "garbage":
        victim.write_bytes(b"\x00" * len(intact))
    else:
        np.save(victim, np.zeros((8, 8, 2), np.float16))
    with caplog.at_level(logging.WARNING, logger="savo"):
        again = val[0]["flows"]
    assert f"recomputing damaged flow cache file {victim}" in caplog.text
    np.testing.assert_allclose(again.numpy(), first.numpy(), atol=2e-4)  # float16 storage
    assert victim.read_bytes() == intact  # rewritten whole


def test_prepare_recomputes_a_truncated_flow_cache_file(tmp_path, caplog):
    root = make_odometry(tmp_path / "odo", {"00": 6, "01": 6}, poses=False)
    cfg = load_config(None, _cache_overrides(root, tmp_path / "flows"))
    first = prepare_flow_cache(cfg, workers=1, progress=False)
    assert first.computed == first.pairs > 0
    victim = sorted(first.cache_dir.rglob("*.npy"))[0]
    intact = victim.read_bytes()
    victim.write_bytes(intact[:100])  # what a full disk during `savo prepare` leaves
    with caplog.at_level(logging.WARNING, logger="savo"):
        again = prepare_flow_cache(cfg, workers=1, progress=False)
    assert again.computed == 1 and f"recomputing damaged flow cache file {victim}" in caplog.text
    assert victim.read_bytes() == intact


def _folder_cfg(root, *extra):
    return ["--config", "cpu", "data.kind=folder", f"data.root={root}", "data.fx=100", "data.seq_len=3",
            "data.height=64", "data.width=64", "loss.tc_spans=[2]", "data.num_workers=0", *extra]


@pytest.mark.parametrize("odd", ["size", "grey"])
def test_folder_with_mixed_sizes_or_colour_and_grey(odd, tmp_path, capsys):
    folder = tmp_path / "frames"
    frames = panning_frames(10, 40, 130)
    for i, img in enumerate(frames):
        write_png(folder / f"{i:03d}.png", img)
    if odd == "size":
        write_png(folder / "004.png", cv2.resize(frames[4], (120, 40)))
        message = "frame size 120x40 differs from the sequence's 130x40"
    else:
        write_png(folder / "004.png", cv2.cvtColor(frames[4], cv2.COLOR_RGB2GRAY))
        message = "grey image in a sequence that starts with colour ones (000.png)"
    assert main(["check-data", *_folder_cfg(folder)]) == 1
    out = capsys.readouterr().out
    assert f"{folder / '004.png'}: {message}" in out
    rc = main(["train", *_folder_cfg(folder), "--out", str(tmp_path / "run"), "--max-steps", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and message in user_error(err, folder / "004.png")
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_video_that_is_a_text_file_or_holds_no_frame(tmp_path, capsys):
    fake = tmp_path / "drive.mp4"
    fake.write_text("<html>404 Not Found</html>\n")
    base = ["--config", "cpu", "data.kind=video", "data.fx=100", "data.seq_len=3", "data.height=64", "data.width=64",
            "loss.tc_spans=[2]"]
    rc = main(["train", *base, f"data.root={fake}", "--out", str(tmp_path / "run"), "--max-steps", "1"])
    assert rc == 2 and "a text file, not a video" in user_error(capsys.readouterr().err, fake)
    empty = tmp_path / "empty.avi"
    cv2.VideoWriter(str(empty), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 64)).release()
    assert main(["check-data", *base, f"data.root={empty}"]) == 1
    assert f"{empty}: the video reports no frames" in capsys.readouterr().out


@pytest.mark.parametrize(
    "text, message",
    [
        ("P1: 1 0 0 0 0 1 0 0 0 0 1 0\nP3: 1 0 0 0 0 1 0 0 0 0 1 0\n", "no P2 / P_rect_02 (colour camera) and no P0 / P_rect_00"),
        ("P2: 700 0 300 0 0 700 100 0 0 0 1 0 5\n", "P2 must have 12 numbers (3x4), got 13"),
    ],
)
def test_calib_without_p0_p2_or_with_the_wrong_count(text, message, tmp_path, capsys):
    folder = tmp_path / "frames"
    for i, img in enumerate(panning_frames(8, 40, 130)):
        write_png(folder / f"{i:03d}.png", img)
    calib = tmp_path / "calib.txt"
    calib.write_text(text)
    args = _folder_cfg(folder)
    args[args.index("data.fx=100")] = f"data.calib={calib}"
    assert main(["check-data", *args]) == 1
    assert f"{calib}: {message}" in capsys.readouterr().out
    # the odometry layout reads its calib.txt the same way (camera image_2: P2)
    root = make_odometry(tmp_path / "odo", {"00": 8})
    (root / "sequences" / "00" / "calib.txt").write_text(text.replace("P0", "PX"))
    with pytest.raises(DataError, match="calib.txt: (no projection matrix for image_2|P2 must have 12)"):
        build_dataset(load_config(None, ["data.kind=kitti_odometry", f"data.root={root}", "data.seq_len=3",
                                         "model.use_tc=false", "data.train_sequences=['00']"]), "train")[0]


def test_check_data_and_prepare_workers_out_of_range(tmp_path, capsys):
    for command in ("check-data", "prepare"):
        assert main([command, "--config", "cpu", "--workers", "0"]) == 2
        assert "--workers must be at least 1" in user_error(capsys.readouterr().err)


def test_intrinsics_text_file_still_reads(tmp_path):
    """The stricter calib reading keeps the forms that were fine: a KITTI file with P2, or 9 numbers."""
    from savo.data.folder import read_intrinsics_file

    kitti = tmp_path / "calib.txt"
    kitti.write_text(odometry_calib_text())
    assert read_intrinsics_file(kitti)[0, 0] == pytest.approx(707.0912)
    only_p0 = tmp_path / "p0.txt"
    only_p0.write_text("P0: 700 0 300 0 0 710 100 0 0 0 1 0\n")
    assert read_intrinsics_file(only_p0)[1, 1] == 710
