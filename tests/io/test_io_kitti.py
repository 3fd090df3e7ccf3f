"""KITTI calibration, image, depth-PNG and timestamp readers on real and malformed files."""

from __future__ import annotations

import numpy as np
import pytest

from savo.errors import DataError
from savo.io.kitti import (
    intrinsics_from_calib,
    read_calib_file,
    read_depth_png,
    read_grey,
    read_image,
    read_odometry_calib,
    read_times,
    write_depth_png,
)
from savo.utils.atomic import atomic_save_image


def test_odometry_calib(kitti_data):
    path = kitti_data / "kitti_odometry" / "sequences" / "06" / "calib.txt"
    calib = read_odometry_calib(path)
    assert calib["P0"].shape == (3, 4) and calib["P1"].shape == (3, 4)
    assert calib["P0"][0, 0] == pytest.approx(707.0912) and calib["P0"][1, 2] == pytest.approx(183.1104)
    assert -calib["P1"][0, 3] / calib["P1"][0, 0] == pytest.approx(0.537, abs=1e-3)  # stereo baseline
    K = intrinsics_from_calib(path, "image_0")
    assert K.dtype == np.float64
    np.testing.assert_allclose(K, [[707.0912, 0, 601.8873], [0, 707.0912, 183.1104], [0, 0, 1]])
    with pytest.raises(DataError, match=r"calib\.txt.*image_2 \(P2 or P_rect_02\)"):
        intrinsics_from_calib(path, "image_2")  # this sample holds only P0 and P1


def test_raw_calib_files(kitti_data):
    folder = kitti_data / "kitti_raw_calib" / "2011_09_26"
    cam = read_calib_file(folder / "calib_cam_to_cam.txt")
    assert "calib_time" not in cam  # non-numeric line skipped
    assert cam["corner_dist"].shape == (1,)
    assert cam["P_rect_02"].shape == (12,) and cam["S_rect_02"].tolist() == [1242.0, 375.0]
    assert cam["T_01"][0] == pytest.approx(-0.537)
    K2 = intrinsics_from_calib(folder / "calib_cam_to_cam.txt", "image_2")
    np.testing.assert_allclose(K2, [[721.5377, 0, 609.5593], [0, 721.5377, 172.854], [0, 0, 1]])
    velo = read_calib_file(folder / "calib_velo_to_cam.txt")
    R = velo["R"].reshape(3, 3)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-5)
    assert velo["T"].shape == (3,) and set(velo) >= {"R", "T", "delta_f", "delta_c"}


def test_object_calib(kitti_data):
    path = kitti_data / "kitti_object" / "training" / "calib" / "000000.txt"
    calib = read_odometry_calib(path)
    for key in ("P0", "P1", "P2", "P3", "Tr_velo_to_cam", "Tr_imu_to_velo"):
        assert calib[key].shape == (3, 4)
    assert calib["R0_rect"].shape == (3, 3)
    K = intrinsics_from_calib(path)  # image_2 by default
    np.testing.assert_allclose(K, calib["P2"][:, :3])
    # The object calib projects velodyne points into image_2: check a real scan lands in the image.
    scan = np.fromfile(kitti_data / "kitti_object" / "training" / "velodyne" / "000000.bin", dtype=np.float32)
    pts = scan.reshape(-1, 4)[:, :3].astype(np.float64)
    Tr = np.vstack([calib["Tr_velo_to_cam"], [0, 0, 0, 1]])
    R0 = np.eye(4)
    R0[:3, :3] = calib["R0_rect"]
    cam = (calib["P2"] @ R0 @ Tr @ np.column_stack([pts, np.ones(len(pts))]).T).T
    front = cam[:, 2] > 1
    uv = cam[front, :2] / cam[front, 2:]
    h, w = read_image(kitti_data / "kitti_object" / "training" / "image_2" / "000000.png").shape[:2]
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    assert 15000 < inside.sum() < 25000


@pytest.mark.parametrize(
    "content, match",
    [
        ("P0: 1 2 3 abc 5\n", r"bad_calib\.txt: line 1 \(P0\): not a number: 'abc'"),
        ("P0: 1 2 3\nthis line has no key\n", r"bad_calib\.txt: line 2: expected 'key: numbers'"),
        ("calib_time: 09-Jan-2012\n", r"bad_calib\.txt: no 'key: numbers' entries"),
        ("P0: 1 nan 3\n", r"bad_calib\.txt: line 1 \(P0\): contains NaN"),
    ],
)
def test_malformed_calib_names_file_and_line(tmp_path, content, match):
    path = tmp_path / "bad_calib.txt"
    path.write_text(content)
    with pytest.raises(DataError, match=match):
        read_calib_file(path)


def test_calib_wrong_matrix_size_and_missing_file(tmp_path):
    path = tmp_path / "short_calib.txt"
    path.write_text("P0: 1 0 2 0 0 1 2 0 0 0 1\n")  # 11 numbers
    with pytest.raises(DataError, match=r"short_calib\.txt: P0 must have 12 numbers"):
        read_odometry_calib(path)
    with pytest.raises(DataError, match=r"short_calib\.txt: P0 must have 12 numbers"):
        intrinsics_from_calib(path, "image_0")
    with pytest.raises(DataError, match=r"missing\.txt: calibration file not found"):
        read_calib_file(tmp_path / "missing.txt")
    with pytest.raises(DataError, match="unknown camera"):
        intrinsics_from_calib(path, "image_9")


def test_read_real_images(kitti_data):
    grey_path = kitti_data / "kitti_odometry" / "sequences" / "06" / "image_0" / "000000.png"
    rgb = read_image(grey_path)
    assert rgb.shape == (370, 1226, 3) and rgb.dtype == np.uint8
    assert np.array_equal(rgb[..., 0], rgb[..., 1]) and np.array_equal(rgb[..., 1], rgb[..., 2])
    grey = read_grey(grey_path)
    assert grey.shape == (370, 1226) and np.array_equal(grey, rgb[..., 0])
    colour = read_image(kitti_data / "kitti_object" / "training" / "image_2" / "000000.png")
    assert colour.shape == (370, 1224, 3) and colour.dtype == np.uint8
    assert not np.array_equal(colour[..., 0], colour[..., 2])


def test_read_image_is_rgb_order(tmp_path):
    img = np.zeros((4, 5, 3), np.uint8)
    img[..., 0] = 200  # red
    atomic_save_image(tmp_path / "red.png", img)
    back = read_image(tmp_path / "red.png")
    assert back[0, 0].tolist() == [200, 0, 0]


def test_unreadable_images(tmp_path):
    with pytest.raises(DataError, match=r"nope\.png: image not found"):
        read_image(tmp_path / "nope.png")
    (tmp_path / "junk.png").write_bytes(b"not a png at all")
    with pytest.raises(DataError, match=r"junk\.png: cannot decode"):
        read_grey(tmp_path / "junk.png")
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(DataError, match=r"empty\.png: cannot decode"):
        read_image(tmp_path / "empty.png")


def test_depth_png_round_trip_and_format(tmp_path):
    depth = np.array([[0.0, 1.0, 12.34], [80.0, np.nan, -3.0], [300.0, 1e-4, 5.5]], dtype=np.float32)
    path = tmp_path / "sub" / "depth.png"
    write_depth_png(path, depth)
    import cv2

    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw[0, 2] == round(12.34 * 256)  # KITTI: metres x 256
    back = read_depth_png(path)
    assert back.dtype == np.float32 and back.shape == (3, 3)
    np.testing.assert_allclose(back[[0, 0, 1, 2], [1, 2, 0, 2]], [1.0, 12.34, 80.0, 5.5], atol=1 / 512)
    assert back[0, 0] == 0 and back[1, 1] == 0 and back[1, 2] == 0  # none, NaN, negative -> no depth
    assert back[2, 0] == pytest.approx(65535 / 256)  # clipped
    assert back[2, 1] == pytest.approx(1 / 256)  # tiny positive depth kept as depth
    assert not list((tmp_path / "sub").glob(".*.tmp"))  # atomic write left no temporary file


def test_depth_png_rejects_8_bit(tmp_path):
    atomic_save_image(tmp_path / "eight.png", np.zeros((3, 3), np.uint8))
    with pytest.raises(DataError, match=r"eight\.png: not a KITTI depth PNG.*uint8"):
        read_depth_png(tmp_path / "eight.png")
    with pytest.raises(DataError, match=r"depth\.jpg: a depth map must be written as \.png"):
        write_depth_png(tmp_path / "depth.jpg", np.ones((2, 2)))


def test_read_times(kitti_data, tmp_path):
    times = read_times(kitti_data / "kitti_odometry" / "sequences" / "06" / "times.txt")
    assert times.dtype == np.float64 and times.shape == (51,)
    assert times[0] == 0.0 and np.all(np.diff(times) > 0)
    assert np.median(np.diff(times)) == pytest.approx(0.1, abs=0.01)  # 10 Hz
    bad = tmp_path / "times.txt"
    bad.write_text("0.0\n0.1\nzero point two\n")
    with pytest.raises(DataError, match=r"times\.txt: line 3: expected one timestamp"):
        read_times(bad)
