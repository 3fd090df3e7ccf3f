"""Pair flows computed once and used twice (savo.infer.engine.known_flows): savo infer's
warm-up hands its flows to the geometric stage, which then does not compute them again."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibration_world import intrinsics, path, render
from infer_fixtures import write_folder
from savo.cli.main import main
from savo.infer.engine.known_flows import KnownFlows

HW = (128, 320)
K_TRUE = intrinsics(60.0, HW)


def _pair(seed: int):
    rng = np.random.default_rng(seed)
    a, b = (rng.integers(0, 255, HW, dtype=np.uint8) for _ in range(2))
    flows = (rng.normal(size=HW + (2,)).astype(np.float32), rng.normal(size=HW + (2,)).astype(np.float32))
    return a, b, flows


def test_a_pair_is_found_by_its_pixels_once_and_a_miss_empties_the_store():
    """take() gives the flows put for the same two frames (equal pixels, other arrays), once;
    the reversed pair is another pair; the first miss drops everything and nothing is kept after."""
    store = KnownFlows()
    (a, b, f_ab), (c, d, f_cd) = _pair(0), _pair(1)
    assert store.put(a, b, f_ab) and store.put(c, d, f_cd) and len(store) == 2
    got = store.take(a.copy(), b.copy())
    assert got is f_ab and store.taken == 1 and store.take(a, b) is None  # taken once: the miss closes it
    assert len(store) == 0 and store.nbytes == 0 and store.closed
    assert not store.put(c, d, f_cd) and store.take(c, d) is None
    fresh = KnownFlows()
    fresh.put(a, b, f_ab)
    assert fresh.take(b, a) is None and len(fresh) == 0


def test_the_budget_bounds_what_is_kept():
    a, b, flows = _pair(2)
    one = sum(f.nbytes for f in flows)
    store = KnownFlows(max_bytes=one)
    c, d, more = _pair(3)
    assert store.put(a, b, flows) and not store.put(c, d, more)
    assert store.nbytes == one and len(store) == 1
    with pytest.raises(ValueError, match="max_bytes"):
        KnownFlows(max_bytes=-1)



def _counting_runs(tiny_ckpt, tmp_path, monkeypatch):
    """(run, taken): ``run(name, *flags)`` runs savo infer with no intrinsics on the ray-cast
    hall turning 2 deg a frame and gives (trajectory_kitti.txt's text, summary.json,
    stream.json); ``taken`` records, for each pair the geometric stage asked the store for,
    whether the warm-up had handed it on."""
    frames = [render(T, K_TRUE, HW) for T in path(24, yaw_deg_per_frame=2.0)]
    folder = str(write_folder(tmp_path / "frames", frames))
    taken = []
    take = KnownFlows.take

    def counting(self, prev, new):
        got = take(self, prev, new)
        taken.append(got is not None)
        return got

    monkeypatch.setattr(KnownFlows, "take", counting)

    def run(name: str, *flags: str) -> tuple[str, dict, dict]:
        out = tmp_path / name
        rc = main(["infer", "--quiet", "--checkpoint", str(tiny_ckpt), "--input", folder, "--out", str(out),
                   "--no-colormap", "--no-plot", *flags])
        assert rc == 0
        return ((out / "trajectory_kitti.txt").read_text(), json.loads((out / "summary.json").read_text()),
                json.loads((out / "stream.json").read_text()))

    return run, taken


def _poses(text: str) -> np.ndarray:
    return np.array([line.split() for line in text.splitlines()], dtype=np.float64)


def test_savo_infer_takes_the_warm_ups_flows_and_gives_the_same_trajectory(tiny_ckpt, tmp_path, monkeypatch):
    """savo infer with no intrinsics on the ray-cast hall: every pair of the warm-up's frames
    reaches the geometric stage from the warm-up (none is computed twice), and the trajectory
    is the same as a run that computes them all again, to where those flows started (the
    warm-up's from zero, the stage's own from the last pair's: measured 3e-4)."""
    run, taken = _counting_runs(tiny_ckpt, tmp_path, monkeypatch)
    shared, summary, _ = run("shared")
    read = summary["intrinsics"]["frames_read"]
    assert summary["intrinsics"]["source"] == "estimated" and taken[: read - 1] == [True] * (read - 1)
    monkeypatch.setattr(KnownFlows, "put", lambda self, prev, new, flows: False)
    taken.clear()
    again, _, _ = run("again")
    assert not any(taken)
    np.testing.assert_allclose(_poses(again), _poses(shared), atol=2e-3)


def test_fine_flow_runs_on_its_own_flows_and_takes_none_of_the_warm_ups(tiny_ckpt, tmp_path, monkeypatch):
    """``savo infer --fine-flow`` with no intrinsics: the warm-up's preset flows are not the
    stage's, so none is handed on; the run says so in stream.json, estimates the same
    intrinsics (the calibration keeps its flows) and its trajectory comes from other flows."""
    run, taken = _counting_runs(tiny_ckpt, tmp_path, monkeypatch)
    preset, summary, info = run("preset")
    assert any(taken) and info["fine_flow"] is False
    taken.clear()
    fine, fine_summary, fine_info = run("fine", "--fine-flow")
    assert not any(taken) and fine_info["fine_flow"] is True
    assert fine_summary["intrinsics"]["fx"] == summary["intrinsics"]["fx"]
    assert fine != preset


def test_fine_flow_settings_reach_the_dis_instances():
    from savo.geometry.depth_fusion import FusionSettings
    from savo.infer.engine.geometric_pose import GeometricPoseSettings
    from savo.infer.engine.odometry import fine_flow_settings

    preset, fine = GeometricPoseSettings(), fine_flow_settings()["geometry"]
    assert preset.preset_flow and not fine.preset_flow
    assert preset.pair_flow().getFinestScale() == 1 and preset.pair_flow().getVariationalRefinementIterations() == 5
    assert fine.pair_flow().getFinestScale() == 0 and fine.pair_flow().getVariationalRefinementIterations() == 0
    assert fine.length_anchor == preset.length_anchor / 2  # its carried lengths are about half as noisy
    assert fine_flow_settings()["fusion"].spread_px == FusionSettings().spread_px / 2  # and its depths
    with pytest.raises(ValueError, match="flow_finest_scale"):
        GeometricPoseSettings(flow_finest_scale=-1)
