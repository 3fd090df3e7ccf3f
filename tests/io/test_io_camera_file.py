"""Calibration files with lens distortion (savo.io.camera_file): KITTI-style key files,
OpenCV FileStorage YAML (written by OpenCV itself), ROS camera_info YAML, plain numbers."""

from __future__ import annotations

import numpy as np
import pytest

from savo.errors import DataError
from savo.io.camera_file import read_camera_file

K = np.array([[500.0, 0.0, 319.5], [0.0, 498.0, 239.5], [0.0, 0.0, 1.0]])
D = np.array([-0.28, 0.07, 0.001, -0.0005, 0.0])


def test_opencv_filestorage_yaml_written_by_opencv(tmp_path):
    """The file OpenCV's own calibration tools write (%YAML:1.0, !!opencv-matrix): K, the
    distortion coefficients and the image size come back exactly."""
    import cv2

    path = tmp_path / "camera.yaml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", D.reshape(1, 5))
    fs.release()
    assert path.read_text().startswith("%YAML")
    cam = read_camera_file(path)
    np.testing.assert_allclose(cam.K, K)
    np.testing.assert_allclose(cam.distortion, D)
    assert cam.image_wh == (640, 480)


def test_ros_camera_info_yaml(tmp_path):
    path = tmp_path / "head_camera.yaml"
    path.write_text(
        "image_width: 640\nimage_height: 480\ncamera_name: head_camera\n"
        f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: [{', '.join(map(str, K.reshape(-1)))}]\n"
        "distortion_model: plumb_bob\n"
        f"distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [{', '.join(map(str, D))}]\n"
        "rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n"
    )
    cam = read_camera_file(path)
    np.testing.assert_allclose(cam.K, K)
    np.testing.assert_allclose(cam.distortion, D)
    assert cam.image_wh == (640, 480)
    path.write_text(path.read_text().replace("plumb_bob", "equidistant"))
    with pytest.raises(DataError, match="fisheye"):
        read_camera_file(path)


def test_kitti_style_files_with_and_without_a_D_line(tmp_path):
    """A P2 line alone: no distortion; a K line with a D line: both; KITTI's own odometry
    calib: P2 wins over P0 and no distortion; all-zero coefficients are no distortion."""
    p = tmp_path / "calib.txt"
    P = np.hstack([K, np.zeros((3, 1))])
    p.write_text("P0: " + " ".join(["1"] * 12) + "\nP2: " + " ".join(map(str, P.reshape(-1))) + "\n")
    cam = read_camera_file(p)
    np.testing.assert_allclose(cam.K, K)
    assert cam.distortion is None and cam.image_wh is None
    p.write_text("K: " + " ".join(map(str, K.reshape(-1))) + "\nD: " + " ".join(map(str, D[:4])) + "\nS: 640 480\n")
    cam = read_camera_file(p)
    np.testing.assert_allclose(cam.distortion, D[:4])
    assert cam.image_wh == (640, 480)
    p.write_text("K: " + " ".join(map(str, K.reshape(-1))) + "\nD: 0 0 0 0 0\n")
    assert read_camera_file(p).distortion is None


@pytest.mark.parametrize(
    "text, message",
    [
        ("K: 500 0 320 0 500 240 0 0 1\nD: -0.2 0.1 0\n", "3 distortion coefficients"),
        ("K: 500 0 320 0 500 240 0 0 1\nD: -0.2 nan 0 0\n", "NaN"),
        ("camera_matrix: {rows: 3, cols: 3, data: [1, 2]}\n", "9 numbers"),
        ("image_width: 640\n", "no camera_matrix"),
        ("camera_matrix: [500, 0, 320, 0, 500, 240, 0, 0, 1]\ndistortion_coefficients: [a, b]\n", "expected a list of numbers"),
        ("camera_matrix: [500, 0, 320\n", "not a readable YAML"),
    ],
)
def test_malformed_files_name_the_file_and_the_fault(tmp_path, text, message):
    path = tmp_path / ("c.yaml" if "camera_matrix" in text or "image_width" in text else "c.txt")
    path.write_text(text)
    with pytest.raises(DataError, match=message) as info:
        read_camera_file(path)
    assert path.name in str(info.value)
