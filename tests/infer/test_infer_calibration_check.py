"""The calibration check (savo.infer.engine.calibration_check): the focal length the video's
motion shows against the one in use, on the ray-cast hall of calibration_world.py (exact K),
a camera that zooms midway, given intrinsics 25 % off, and the right ones."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from calibration_world import intrinsics, path, render
from savo.cli.main import main
from savo.infer.engine.odometry import Odometry

HW = (128, 320)
WIDE, NARROW = intrinsics(60.0, HW), intrinsics(45.0, HW)  # fx 277.1 and 386.3: a 1.39x zoom
ZOOM_AT = 36
POSES = path(84, yaw_deg_per_frame=2.0)


@pytest.fixture(scope="module")
def zooming() -> list[np.ndarray]:
    return [render(T, WIDE if i < ZOOM_AT else NARROW, HW) for i, T in enumerate(POSES)]


def _run(ckpt, K, frames, **kw) -> Odometry:
    vo = Odometry.from_checkpoint(ckpt, K=K, **kw)
    for f in frames:
        vo.step(np.repeat(f[..., None], 3, axis=2))
    return vo


def test_a_zoom_is_detected_where_it_happens(zooming, tiny_ckpt, caplog):
    """The given (right) intrinsics hold for the first windows; after the zoom the windows
    show the narrow focal length: one 'changed' event at the zoom's window (frame 36), its
    focal length within 20 % of the narrow camera's (a narrow camera's windows scatter more),
    a warning; the intrinsics in use stay those given (the trajectory keeps one camera)."""
    with caplog.at_level("WARNING"):
        vo = _run(tiny_ckpt, WIDE, zooming)
    rec = vo.calibration_check.record(len(zooming))
    assert len(rec["events"]) == 1, rec
    event = rec["events"][0]
    assert event["kind"] == "changed" and event["frame"] == ZOOM_AT
    assert abs(event["fx_reference"] / WIDE[0, 0] - 1.0) < 1e-4 and abs(event["fx_video"] / NARROW[0, 0] - 1.0) < 0.2
    assert "changed at about frame 36" in caplog.text and "zoom" in caplog.text
    np.testing.assert_allclose(vo.native_intrinsics, WIDE)


def test_given_intrinsics_off_by_25_percent_disagree_and_right_ones_do_not(zooming, tiny_ckpt, caplog):
    """Before the zoom: a focal length 25 % long is 'disagrees' with the video's (within 3 %
    of the truth) from the first window; the true one gives no event."""
    wrong = WIDE.copy()
    wrong[0, 0] = wrong[1, 1] = 1.25 * WIDE[0, 0]
    with caplog.at_level("WARNING"):
        vo = _run(tiny_ckpt, wrong, zooming[:ZOOM_AT])
    rec = vo.calibration_check.record(ZOOM_AT)
    assert [e["kind"] for e in rec["events"]] == ["disagrees"] and rec["events"][0]["frame"] == 0
    assert abs(rec["fx_video"] / WIDE[0, 0] - 1.0) < 0.03
    assert "the given focal length" in caplog.text
    right = _run(tiny_ckpt, WIDE, zooming[:ZOOM_AT])
    rec = right.calibration_check.record(ZOOM_AT)
    assert rec["events"] == [] and rec["windows_observing"] >= 3 and abs(rec["fx_video"] / WIDE[0, 0] - 1.0) < 0.03
    off = _run(tiny_ckpt, WIDE, zooming[:14], check_intrinsics=False)
    assert off.calibration_check is None


def test_savo_infer_summary_carries_the_check(zooming, tiny_ckpt, tmp_path, capsys):
    """savo infer --fx 25 % off: summary.json's intrinsics.check holds the event and the
    focal length the video shows; the warning is on stderr; the run itself succeeds."""
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, f in enumerate(zooming[:ZOOM_AT]):
        cv2.imwrite(str(folder / f"{i:06d}.png"), f)
    out = tmp_path / "out"
    rc = main(["infer", "--checkpoint", str(tiny_ckpt), "--input", str(folder), "--out", str(out),
               "--fx", str(1.25 * WIDE[0, 0]), "--no-colormap", "--no-plot"])
    err = capsys.readouterr().err
    assert rc == 0, err
    check = json.loads((out / "summary.json").read_text())["intrinsics"]["check"]
    assert [e["kind"] for e in check["events"]] == ["disagrees"] and abs(check["fx_video"] / WIDE[0, 0] - 1.0) < 0.03
    assert check["cpu_ms_per_frame"] >= 0 and "differs from the one the video shows" in err


def test_a_zoom_in_a_video_without_calibration_is_flagged_not_averaged(zooming, tiny_ckpt, tmp_path, capsys):
    """savo infer with no intrinsics on the zooming video: the warm-up's estimate is the camera
    before the zoom (the windows across the zoom do not fit one camera and are left out, not
    averaged in: within 3 % of the wide focal length), and the check after it reports the
    change at the zoom's window in summary.json and on stderr."""
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, f in enumerate(zooming):
        cv2.imwrite(str(folder / f"{i:06d}.png"), f)
    out = tmp_path / "out"
    rc = main(["infer", "--checkpoint", str(tiny_ckpt), "--input", str(folder), "--out", str(out),
               "--no-colormap", "--no-plot"])
    err = capsys.readouterr().err
    assert rc == 0, err
    rec = json.loads((out / "summary.json").read_text())["intrinsics"]
    assert rec["source"] == "estimated" and abs(rec["fx"] / WIDE[0, 0] - 1.0) < 0.03, rec
    assert rec["frames_observing"] <= ZOOM_AT
    events = rec["check"]["events"]
    assert [e["kind"] for e in events] == ["changed"] and events[0]["frame"] == ZOOM_AT, events
    assert abs(events[0]["fx_video"] / NARROW[0, 0] - 1.0) < 0.2
    assert "zoom" in err
