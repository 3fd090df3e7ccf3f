"""Your own footage: an image folder or a video file, intrinsics from data.calib or data.fx."""

import cv2
import numpy as np
import pytest
import torch

from data_fixtures import odometry_calib_text, panning_frames, write_png
from savo.config import load_config
from savo.data import build_dataset
from savo.errors import ConfigError, DataError


def cfg_for(kind, root, *overrides):
    return load_config(None, ["model.use_tc=false", f"data.kind={kind}", f"data.root={root}", "data.seq_len=3",
                              "data.height=64", "data.width=192", "data.augment=false", *overrides])


@pytest.fixture
def folder(tmp_path):
    d = tmp_path / "frames"
    for i, img in enumerate(panning_frames(12, 40, 130)):
        write_png(d / f"img{i}.png", img)  # natural order: img2 before img10
    return d


def test_folder_in_natural_order_with_manual_intrinsics(folder):
    ds = build_dataset(cfg_for("folder", folder, "data.fx=100"), "train")
    assert ds.files[:3] == ["img0.png", "img1.png", "img2.png"] and ds.files[-1] == "img11.png"
    assert ds.sequences == ["frames"]
    K = ds.intrinsics("frames")
    np.testing.assert_allclose(K, [[100, 0, 64.5], [0, 100, 19.5], [0, 0, 1]])
    item = ds[0]
    assert item["images"].shape == (3, 3, 64, 192)
    np.testing.assert_allclose(item["flows"][:, 0, 8:-8, 16:-16].median(), -2 / 130, atol=0.3 / 192)


def test_intrinsics_files(folder, tmp_path):
    kitti = tmp_path / "calib.txt"
    kitti.write_text(odometry_calib_text())
    K = build_dataset(cfg_for("folder", folder, f"data.calib={kitti}"), "train").intrinsics("frames")
    assert K[0, 0] == pytest.approx(707.0912)
    plain = tmp_path / "K.txt"
    plain.write_text("500 0 320\n0 510 240\n0 0 1\n")
    K = build_dataset(cfg_for("folder", folder, f"data.calib={plain}"), "train").intrinsics("frames")
    np.testing.assert_allclose(K, [[500, 0, 320], [0, 510, 240], [0, 0, 1]])
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3 4\n")
    with pytest.raises(DataError, match="bad.txt.*9 numbers"):
        build_dataset(cfg_for("folder", folder, f"data.calib={bad}"), "train")[0]
    with pytest.raises(ConfigError, match="data.calib=FILE"):
        build_dataset(cfg_for("folder", folder), "train")
    with pytest.raises(ConfigError, match="not both"):
        build_dataset(cfg_for("folder", folder, f"data.calib={plain}", "data.fx=3"), "train")


def test_long_folder_holds_out_its_end(tmp_path):
    d = tmp_path / "long"
    for i, img in enumerate(panning_frames(40, 40, 130)):
        write_png(d / f"{i:04d}.jpg", img)
    cfg = cfg_for("folder", d, "data.fx=100")
    train, val = build_dataset(cfg, "train"), build_dataset(cfg, "val")
    assert train.frame_ids("long").tolist() == list(range(36))
    assert val.frame_ids("long").tolist() == list(range(36, 40))
    assert train.held_out_start == val.held_out_start == 36  # savo adapt's held-out check starts there
    short = tmp_path / "short"
    for i, img in enumerate(panning_frames(6, 40, 130)):
        write_png(short / f"{i:04d}.jpg", img)
    assert build_dataset(cfg_for("folder", short, "data.fx=100"), "train").held_out_start is None


def test_video_decodes_on_demand(tmp_path):
    path = tmp_path / "clip.avi"
    frames = panning_frames(10, 48, 128)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (128, 48))
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG video")
    for f in frames:
        writer.write(np.ascontiguousarray(f[:, :, ::-1]))
    writer.release()
    ds = build_dataset(cfg_for("video", path, "data.fx=90"), "train")
    assert ds.frame_count == 10
    assert ds.frame_ids("clip").tolist() == list(range(6)) and len(ds) == 3  # last 4 frames held out for val
    backwards = ds.load_frames("clip", [5])[0]  # seek
    first = ds.load_frames("clip", [0, 1])  # seek back, then sequential
    assert np.abs(first[0].astype(int) - frames[0]).mean() < 8  # JPEG-compressed
    assert np.abs(backwards.astype(int) - frames[5]).mean() < 8
    assert np.abs(first[1].astype(int) - frames[0]).mean() > 2 * np.abs(first[1].astype(int) - frames[1]).mean()
    a, b = ds[2], ds[2]
    assert torch.equal(a["images"], b["images"]) and a["frame_ids"].tolist() == [3, 4, 5]
    with pytest.raises(DataError, match="frame 10"):
        ds.load_frames("clip", [10])


def test_calib_with_lens_distortion_undistorts_the_frames(folder, tmp_path):
    """data.calib with distortion coefficients (savo adapt --calib, savo train): the frames the
    dataset loads are the pinhole camera's (undistorted with the same K), and K is the file's;
    without coefficients they are the files' own pixels."""
    from savo.geometry.lens import undistort_image, undistortion_maps
    from savo.io.kitti import read_image

    K = np.array([[120.0, 0.0, 64.5], [0.0, 120.0, 19.5], [0.0, 0.0, 1.0]])
    lens = np.array([-0.3, 0.05, 0.0, 0.0])
    calib = tmp_path / "lens.txt"
    calib.write_text("K: " + " ".join(map(str, K.reshape(-1))) + "\nD: " + " ".join(map(str, lens)) + "\n")
    ds = build_dataset(cfg_for("folder", folder, f"data.calib={calib}"), "train")
    raw = read_image(folder / "img3.png")
    np.testing.assert_array_equal(ds.load_image("frames", 3), undistort_image(raw, undistortion_maps(K, lens, raw.shape[:2])))
    assert np.abs(ds.load_image("frames", 3).astype(float) - raw).mean() > 1.0
    np.testing.assert_allclose(ds.intrinsics("frames"), K)
    plain = tmp_path / "plain.txt"
    plain.write_text(" ".join(map(str, K.reshape(-1))))
    np.testing.assert_array_equal(build_dataset(cfg_for("folder", folder, f"data.calib={plain}"), "train").load_image("frames", 3), raw)
