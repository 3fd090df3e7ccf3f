"""The networks against the geometry on held-out frames (savo.infer.held_out_geometry), on
the ray-cast hall of calibration_world.py (exact K)."""

from __future__ import annotations

import math

import numpy as np

from calibration_world import intrinsics, path, render
from infer_fixtures import write_folder
from savo.infer.held_out_geometry import network_against_geometry
from savo.infer.stream.sources import open_source

HW = (128, 320)
K = intrinsics(60.0, HW)


def _folder(tmp_path, name: str, yaw: float, n: int = 14):
    frames = [render(T, K, HW) for T in path(n, yaw_deg_per_frame=yaw)]
    return write_folder(tmp_path / name, frames)


def test_an_untrained_network_disagrees_with_the_geometry_by_the_turn(tiny_ckpt, tmp_path):
    """An untrained network hardly turns: on a drive turning 2 degrees a frame its steps are
    about 2 degrees from the geometric ones, on a straight drive well under one; the count
    starts at the given frame."""
    turning = network_against_geometry(tiny_ckpt, open_source(_folder(tmp_path, "turning", 2.0)), 4, K)
    straight = network_against_geometry(tiny_ckpt, open_source(_folder(tmp_path, "straight", 0.0)), 4, K)
    assert turning["frames"] == straight["frames"] == 10 and turning["steps"] >= 7 and straight["steps"] >= 7
    assert 1.5 < turning["rotation_deg"] < 2.5 and straight["rotation_deg"] < 0.5
    for rec in (turning, straight):
        assert 0 <= rec["translation_direction_deg"] <= 180 and math.isfinite(rec["depth_log_l1"]) and rec["depth_log_l1"] >= 0


def test_a_blank_video_gives_no_figure_and_no_nan(tiny_ckpt, tmp_path):
    folder = write_folder(tmp_path / "blank", [np.full(HW, 128, np.uint8)] * 6)
    rec = network_against_geometry(tiny_ckpt, open_source(folder), 0, K)
    assert rec["steps"] == 0 and rec["rotation_deg"] is None and rec["translation_direction_deg"] is None
    assert rec["frames"] == 6
    assert network_against_geometry(tiny_ckpt, open_source(folder), 1, K, max_frames=3)["frames"] == 3
