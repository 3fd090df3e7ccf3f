"""Eigen-split ground truth from velodyne scans: the community's projection rules."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from savo.errors import DataError
from savo.eval.velodyne import (
    EigenTestFrame,
    export_gt_depths,
    generate_depth_map,
    generate_depth_map_object,
    load_gt_depths,
    load_velodyne_points,
    project_velodyne_to_depth,
    read_eigen_test_files,
    save_gt_depths,
    split_file,
)


def _write_scan(path: Path, xyz: list[tuple[float, float, float]]) -> Path:
    pts = np.zeros((len(xyz), 4), dtype=np.float32)
    pts[:, :3] = xyz
    pts[:, 3] = 0.3  # reflectance, replaced by 1 when loading
    pts.tofile(path)
    return path


def _reference_raster(points: np.ndarray, P: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Point-by-point statement of the community rules, to check the vectorised version."""
    depth = np.zeros(shape)
    for x in points.astype(np.float64):
        if x[0] < 0:
            continue
        u, v, z = P @ x
        if z <= 0:
            continue
        col, row = np.round(u / z) - 1, np.round(v / z) - 1
        if 0 <= col < shape[1] and 0 <= row < shape[0]:
            r, c = int(row), int(col)
            if depth[r, c] == 0 or z < depth[r, c]:
                depth[r, c] = z
    return depth.astype(np.float32)


# ----------------------------------------------------------------------------- rules


def test_pixel_convention_nearest_point_and_dropped_points(tmp_path):
    # Velodyne coordinates used directly as camera coordinates: P = K [I | 0].
    K = np.array([[100.0, 0, 10.0], [0, 100.0, 5.0], [0, 0, 1]])
    P = K @ np.hstack([np.eye(3), np.zeros((3, 1))])
    scan = _write_scan(
        tmp_path / "s.bin",
        [
            (1.0, 0.0, 10.0),  # u = 100*1/10 + 10 = 20 -> col 19; v = 5 -> row 4
            (0.5, 0.0, 5.0),  # same pixel, nearer: kept
            (2.0, 0.0, 20.0),  # same pixel, farther: discarded
            (-0.5, 0.0, 10.0),  # x < 0 (behind the velodyne): dropped although z > 0
            (-0.94, 0.0, 10.0),  # dropped as well (would be col 0)
            (0.0, 0.0, 10.0),  # x = 0 kept: u = 10 -> col 9, row 4
            (0.0, 0.0, -10.0),  # negative depth: dropped
        ],
    )
    pts = load_velodyne_points(scan)
    assert pts.dtype == np.float32 and np.all(pts[:, 3] == 1.0)
    depth = project_velodyne_to_depth(pts, P, (10, 30))
    assert depth.dtype == np.float32 and depth.shape == (10, 30)
    assert depth[4, 19] == pytest.approx(5.0)
    assert depth[4, 9] == pytest.approx(10.0)
    assert np.count_nonzero(depth) == 2
    vel = project_velodyne_to_depth(pts, P, (10, 30), vel_depth=True)
    assert vel[4, 19] == pytest.approx(0.5) and vel[4, 9] == 0.0  # velodyne x stored (0 = no depth)


def test_round_minus_one_keeps_only_pixels_inside_the_image():
    K = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1]])
    P = np.hstack([K, np.zeros((3, 1))])
    # u_proj = 0.6 -> round 1 -> col 0 (kept); u_proj = 0.4 -> round 0 -> col -1 (dropped);
    # u_proj = 8.6 -> col 8 of W = 9 (kept); 9.6 -> col 9 (dropped).
    pts = np.array([[0.6, 1.0, 1.0, 1], [0.4, 2.0, 1.0, 1], [8.6, 3.0, 1.0, 1], [9.6, 4.0, 1.0, 1]], np.float32)
    depth = project_velodyne_to_depth(pts, P, (5, 9))
    assert depth[0, 0] == 1.0 and depth[2, 8] == 1.0
    assert np.count_nonzero(depth) == 2


# ----------------------------------------------------------------------------- real data


@pytest.mark.parametrize("frame", ["000000", "000001", "000002"])
def test_object_scans_project_about_20k_points_at_4_to_79_m(kitti_data, frame):
    root = kitti_data / "kitti_object" / "training"
    image = cv2.imread(str(root / "image_2" / f"{frame}.png"))
    depth = generate_depth_map_object(root / "calib" / f"{frame}.txt", root / "velodyne" / f"{frame}.bin", image.shape[:2])
    assert depth.shape == image.shape[:2] and depth.dtype == np.float32
    d = depth[depth > 0]
    assert 17_000 < d.size < 21_000
    assert d.min() > 4.0 and d.max() < 80.0


def test_vectorised_raster_matches_point_by_point_rules(kitti_data):
    from savo.io.kitti import read_calib_file

    root = kitti_data / "kitti_object" / "training"
    calib = read_calib_file(root / "calib" / "000001.txt")
    R0, Tr = np.eye(4), np.eye(4)
    R0[:3, :3] = calib["R0_rect"].reshape(3, 3)
    Tr[:3, :] = calib["Tr_velo_to_cam"].reshape(3, 4)
    P = calib["P2"].reshape(3, 4) @ R0 @ Tr
    pts = load_velodyne_points(root / "velodyne" / "000001.bin")
    np.testing.assert_array_equal(project_velodyne_to_depth(pts, P, (375, 1242)), _reference_raster(pts, P, (375, 1242)))


def _raw_layout(kitti_data: Path, tmp: Path) -> Path:
    """KITTI raw layout: real 2011_09_26 calibration + a real scan as drive 0002 frame 69."""
    date = tmp / "raw" / "2011_09_26"
    scans = date / "2011_09_26_drive_0002_sync" / "velodyne_points" / "data"
    scans.mkdir(parents=True)
    for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt"):
        shutil.copy(kitti_data / "kitti_raw_calib" / "2011_09_26" / name, date / name)
    shutil.copy(kitti_data / "kitti_object" / "training" / "velodyne" / "000000.bin", scans / "0000000069.bin")
    return tmp / "raw"


def test_raw_format_gives_a_plausible_map(kitti_data, tmp_path):
    raw = _raw_layout(kitti_data, tmp_path)
    scan = raw / "2011_09_26" / "2011_09_26_drive_0002_sync" / "velodyne_points" / "data" / "0000000069.bin"
    from savo.data.kitti_raw import generate_depth_map as public_api  # the documented import path

    depth = public_api(raw / "2011_09_26", scan, cam=2)
    assert depth.shape == (375, 1242)  # S_rect_02 = 1242 x 375
    d = depth[depth > 0]
    assert d.size > 15_000 and d.min() > 1.0 and d.max() < 80.0
    # The camera-3 map is the same scene seen 0.54 m to the right: shifted, not identical.
    right = generate_depth_map(raw / "2011_09_26", scan, cam=3)
    assert (right > 0).sum() > 15_000 and not np.array_equal(depth, right)
    # vel_depth stores the velodyne x, which differs from the camera depth by the
    # velodyne->camera offset (about 0.27 m along the forward axis).
    vel = generate_depth_map(raw / "2011_09_26", scan, vel_depth=True)
    both = (vel > 0) & (depth > 0)
    assert 0.1 < np.median(vel[both] - depth[both]) < 0.5


def test_export_save_load_round_trip_and_missing_files(kitti_data, tmp_path):
    raw = _raw_layout(kitti_data, tmp_path)
    frames = [EigenTestFrame("2011_09_26", "2011_09_26_drive_0002_sync", 69, 2)]
    maps = export_gt_depths(raw, frames)
    out = tmp_path / "gt_depths.npz"
    save_gt_depths(out, maps)
    loaded = load_gt_depths(out)
    assert len(loaded) == 1 and np.array_equal(loaded[0], maps[0])
    # Maps of different sizes (several calibration days) go into an object array.
    save_gt_depths(out, [maps[0], maps[0][:370, :1224]])
    assert [m.shape for m in load_gt_depths(out)] == [(375, 1242), (370, 1224)]
    frames.append(EigenTestFrame("2011_09_26", "2011_09_26_drive_0002_sync", 70, 2))
    with pytest.raises(DataError, match="0000000070.bin"):
        export_gt_depths(raw, frames)
    with pytest.raises(DataError, match="calib_cam_to_cam.txt"):
        export_gt_depths(raw, [EigenTestFrame("2011_09_28", "2011_09_28_drive_0002_sync", 1, 2)])


def test_unreadable_inputs_raise_data_errors_naming_the_file(tmp_path):
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"\x00" * 10)
    with pytest.raises(DataError, match="bad.bin"):
        load_velodyne_points(bad)
    with pytest.raises(DataError, match="calib_cam_to_cam.txt"):
        generate_depth_map(tmp_path, bad)
    (tmp_path / "x.npz").write_bytes(b"not a zip")
    with pytest.raises(DataError, match="x.npz"):
        load_gt_depths(tmp_path / "x.npz")


def test_eigen_test_lists_in_both_layouts(tmp_path):
    frames = read_eigen_test_files(split_file("eigen"))
    assert len(frames) == 697
    assert frames[0] == EigenTestFrame("2011_09_26", "2011_09_26_drive_0002_sync", 69, 2)
    assert frames[0].velodyne_path(Path("R")) == Path(
        "R/2011_09_26/2011_09_26_drive_0002_sync/velodyne_points/data/0000000069.bin"
    )
    lst = tmp_path / "list.txt"
    lst.write_text("2011_09_26/2011_09_26_drive_0002_sync 0000000069 l\n2011_09_30/2011_09_30_drive_0016_sync 12 r\n")
    assert read_eigen_test_files(lst) == [
        EigenTestFrame("2011_09_26", "2011_09_26_drive_0002_sync", 69, 2),
        EigenTestFrame("2011_09_30", "2011_09_30_drive_0016_sync", 12, 3),
    ]
    lst.write_text("2011_09_26/2011_09_26_drive_0002_sync 0000000069 x\n")
    with pytest.raises(DataError, match="line 1"):
        read_eigen_test_files(lst)
