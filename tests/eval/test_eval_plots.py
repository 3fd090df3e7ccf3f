"""Evaluation figures: depth colour maps and trajectory / error plots written atomically."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from savo.eval.plots import colorize_depth, errors_by_length, plot_errors_vs_length, plot_trajectory


def test_colorize_depth_near_is_bright_and_missing_is_black():
    depth = np.tile(np.linspace(2.0, 80.0, 64, dtype=np.float32), (8, 1))
    depth[:, :4] = 0.0  # no depth
    rgb = colorize_depth(depth)
    assert rgb.shape == (8, 64, 3) and rgb.dtype == np.uint8
    assert np.all(rgb[:, :4] == 0)
    brightness = rgb[0].astype(int).sum(axis=1)
    assert brightness[4] > brightness[30] > brightness[63]  # nearer -> brighter (magma of disparity)
    # a disparity map gives the same picture as the depth it encodes
    disp = np.where(depth > 0, 1.0 / np.maximum(depth, 1e-9), 0.0)
    np.testing.assert_array_equal(colorize_depth(disp, is_disparity=True), rgb)
    with pytest.raises(ValueError):
        colorize_depth(np.zeros((2, 2, 2)))


def test_trajectory_and_error_plots_are_written(tmp_path):
    t = np.linspace(0, 2 * np.pi, 200)
    gt = np.stack([100 * np.cos(t), np.zeros_like(t), 100 * np.sin(t)], axis=1)
    pred = gt * 1.05
    plot_trajectory(gt, pred, tmp_path / "traj.png", labels=["ours"], title="seq 09")
    img = cv2.imread(str(tmp_path / "traj.png"))
    assert img is not None and img.shape[0] > 100 and img.std() > 0
    segments = np.array([[0, 0.001, 0.02, 100, 10], [10, 0.003, 0.04, 100, 10], [0, 0.002, 0.01, 200, 10]])
    lengths, t_err, r_err = errors_by_length(segments)
    np.testing.assert_allclose(lengths, [100, 200])
    np.testing.assert_allclose(t_err, [3.0, 1.0])
    np.testing.assert_allclose(r_err, np.array([0.002, 0.002]) / np.pi * 180 * 100)
    plot_errors_vs_length(segments, tmp_path / "t.png", tmp_path / "r.png")
    assert cv2.imread(str(tmp_path / "t.png")) is not None and cv2.imread(str(tmp_path / "r.png")) is not None
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave no temporary files
