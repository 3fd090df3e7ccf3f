"""Self-calibration (savo.geometry.self_calibration): the focal length and principal point of
a camera from its own video, on worlds with exact intrinsics (the ray-cast hall of
calibration_world.py through the engine's DIS flow; exact projected tracks), a straight, a
static and a blank video (the prior with the reason, never NaN), and real KITTI frames."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from calibration_world import flows, intrinsics, path, render
from savo.geometry.self_calibration import (
    PRIOR_FX_RATIO,
    SelfCalibrationSettings,
    calibrate_window,
    chain_tracks,
    combine_windows,
    estimate_from_windows,
    estimate_intrinsics,
    joint_principal_point,
    prior_intrinsics,
    window_tracks,
    window_turn_deg,
)
from savo.geometry.two_view import rotation_angle_deg, rotation_between_rays


def _drive(hfov: float, hw: tuple[int, int], yaw: float, frames: int = 28, offset=(0.0, 0.0)):
    """(K, grey frames) of a drive through the hall."""
    K = intrinsics(hfov, hw, offset)
    images = [render(T, K, hw) for T in path(frames, yaw_deg_per_frame=yaw)]
    return K, images


# ------------------------------------------------------------------ turning drives: the estimate
@pytest.mark.parametrize(
    ("hfov", "hw", "yaw", "frames"),
    [(40.0, (120, 360), 2.0, 36), (50.0, (120, 320), 2.0, 28), (60.0, (128, 320), 2.0, 28),
     (80.0, (144, 256), 2.5, 28), (100.0, (144, 256), 3.0, 28)],
)
def test_turning_drive_gives_the_focal_length_within_2_percent(hfov, hw, yaw, frames):
    """A drive that turns left and right by 2-3 deg a frame: the focal length within 2 % at
    fields of view 40-100 deg and four sizes (the issue's goal on synthetic worlds; measured
    -0.4 to +1.3 % with the windows tracked both ways), observed, with a finite confidence.
    The principal point is at the centre: the joint fit puts it within a camera's own offset
    of it, so only its cx is taken (measured 0.4-3.8 px, at most 1.2 % of the width; bound
    2 %) and cy stays at the centre."""
    K, images = _drive(hfov, hw, yaw, frames)
    est = estimate_intrinsics(*flows(images))
    assert est.source == "estimated" and est.observed and est.reason == ""
    assert abs(est.fx / K[0, 0] - 1.0) < 0.02, (est.fx, K[0, 0])
    assert est.K[1, 1] == est.K[0, 0]  # square pixels
    assert est.principal_point == "horizontal"
    assert abs(est.K[0, 2] - K[0, 2]) < 0.02 * hw[1] and est.K[1, 2] == (hw[0] - 1) / 2
    assert 0.0 < est.sd_log_f < 0.03 and 0.0 < est.confidence <= 1.0
    assert est.windows >= 3 and est.frames >= 12


def test_off_centre_principal_point_is_found():
    """A camera whose principal point lies 30 px right of and 10 px above the centre of a
    320 px wide image (a crop): the joint fit of the windows puts it within 2 px, and the focal
    length stays within 2 %."""
    K, images = _drive(60.0, (128, 320), 2.0, offset=(30.0, -10.0))
    est = estimate_intrinsics(*flows(images))
    assert est.observed and est.principal_point == "estimated"
    assert abs(est.K[0, 2] - K[0, 2]) < 2.0 and abs(est.K[1, 2] - K[1, 2]) < 2.0, est.K
    assert abs(est.fx / K[0, 0] - 1.0) < 0.02


@pytest.mark.parametrize("dx", [6.0, -6.0])
def test_a_cameras_own_horizontal_offset_is_found(dx):
    """A principal point 6 px (1.9 % of the width) beside the centre, as a camera's own offset
    (KITTI's: 0.9 %): below the crop threshold, so only cx is taken, and it lies within 1.5 px
    of the truth (measured 0.1-0.5 px), where the centre was 6 px off; cy stays at the centre."""
    K, images = _drive(60.0, (128, 320), 2.0, offset=(dx, 0.0))
    est = estimate_intrinsics(*flows(images))
    assert est.observed and est.principal_point == "horizontal"
    assert abs(est.K[0, 2] - K[0, 2]) < 1.5, (est.K[0, 2], K[0, 2])
    assert est.K[1, 2] == (128 - 1) / 2 and abs(est.fx / K[0, 0] - 1.0) < 0.02


def test_estimating_again_with_a_cache_gives_the_same_answer():
    """A stream estimates again as windows come (the warm-up: every 48 frames): with the
    windows' fits kept in ``cache`` it fits only the new ones, and answers as a fresh
    estimate does (the off-centre camera: its second pass at the found principal point is
    cached by K too)."""
    K, images = _drive(60.0, (128, 320), 2.0, offset=(30.0, -10.0))
    windows = window_tracks(*flows(images), SelfCalibrationSettings())
    hw = images[0].shape[:2]
    cache: dict = {}
    first = estimate_from_windows(windows[:3], hw, cache=cache)
    assert first.windows <= 3
    kept = len(cache)
    again = estimate_from_windows(windows, hw, cache=cache)
    fresh = estimate_from_windows(windows, hw)
    np.testing.assert_allclose(again.K, fresh.K, rtol=1e-12)
    assert (again.windows, again.sd_log_f, again.principal_point) == (fresh.windows, fresh.sd_log_f, fresh.principal_point)
    assert len(cache) > kept  # the new windows' fits were added, the first ones reused
    np.testing.assert_allclose(estimate_from_windows(windows, hw, cache=cache).K, fresh.K, rtol=1e-12)


def test_window_fit_is_exact_on_exact_tracks():
    """Noise-free projected tracks of random points seen from a turning, moving camera: the
    window's bundle adjustment finds f within 0.1 % from the prior 20 % off, and with the
    principal point free finds it within 0.2 px; the joint fit of two windows as well."""
    rng = np.random.default_rng(0)
    hw = (120, 320)
    K = intrinsics(65.0, hw, (12.0, -6.0))
    X = np.stack([rng.uniform(-8, 8, 400), rng.uniform(-3, 1.5, 400), rng.uniform(10, 40, 400)], axis=1)

    def tracks_of(yaw_sign: float) -> np.ndarray:
        poses = path(10, yaw_deg_per_frame=2.0 * yaw_sign)
        out = []
        for T in poses:  # camera-to-world; X is in the first camera's world frame
            T_cw = np.linalg.inv(poses[0]) @ T
            Xc = (X - T_cw[:3, 3]) @ T_cw[:3, :3]
            p = Xc @ K.T
            out.append(p[:, :2] / p[:, 2:3])
        return np.stack(out, axis=1)

    tr = tracks_of(1.0)
    K0 = prior_intrinsics(hw)  # 0.7 w: 20 % off this camera's 0.78 w
    K0[0, 2], K0[1, 2] = K[0, 2], K[1, 2]
    fit = calibrate_window(tr, hw, K0, estimate_principal_point=False)
    assert fit is not None and abs(fit.fx / K[0, 0] - 1.0) < 1e-3 and fit.rms_px < 1e-3
    assert math.isfinite(fit.sd_log_f) and fit.rotation_deg > 5.0
    free = calibrate_window(tr, hw, prior_intrinsics(hw), estimate_principal_point=True)
    assert free is not None and abs(free.cx - K[0, 2]) < 0.2 and abs(free.cy - K[1, 2]) < 0.2
    assert abs(free.fx / K[0, 0] - 1.0) < 1e-3
    joint = joint_principal_point([tr, tracks_of(-1.0)], hw, prior_intrinsics(hw))
    assert joint is not None
    assert abs(joint[0] / K[0, 0] - 1.0) < 1e-3 and abs(joint[1] - K[0, 2]) < 0.2 and abs(joint[2] - K[1, 2]) < 0.2


@pytest.mark.parametrize("globals_", ["f", "f, cx, cy", "f, k1"])
def test_window_jacobian_is_the_residuals_derivative_and_its_normal_equations_the_dense_ones(globals_):
    """The window bundle adjustment's per-frame Jacobian (each frame's residuals in its own
    columns) against central differences of its residual through its own update, and its
    normal equations against the dense ``J^T W J`` built from it: the fit's speed-up keeps the
    same linear algebra."""
    import savo.geometry.self_calibration as sc

    hw = (120, 320)
    K = intrinsics(65.0, hw)
    tr = _projected_tracks(K, 2.0, np.array([0.05, 0.0, 0.8]), frames=6)
    tr = tr + np.random.default_rng(1).normal(0.0, 0.3, tr.shape)  # residuals that are not zero
    win = sc._prepare(tr, prior_intrinsics(hw), globals_ == "f, cx, cy", 300)
    if globals_ == "f, k1":
        win = sc._Window(win.obs, win.f, win.cx, win.cy, win.R, win.t, win.rho, False, 0.01, True)
        win.radius_scale = hw[1] / 2.0
    r, m, Y = win.residual()
    J, Jr, B = win.jacobians(m, Y)
    n_pts, n_frames = r.shape[:2]
    cols, _ = sc._frame_columns(n_frames, win.g)
    dense = np.zeros((n_pts, n_frames, 2, win.nc + 1))
    for k in range(n_frames):
        dense[:, k][..., cols[k]] = J[:, k]
    dense = dense[..., : win.nc]
    eps = 1e-6
    for c in range(win.nc):
        dc = np.zeros(win.nc)
        dc[c] = eps
        up = win.residual(*win.apply(dc, np.zeros(n_pts), B))[0]
        down = win.residual(*win.apply(-dc, np.zeros(n_pts), B))[0]
        np.testing.assert_allclose((up - down) / (2 * eps), dense[..., c], atol=2e-4 * max(1.0, np.abs(dense[..., c]).max()))
    dr = np.full(n_pts, eps)
    numeric_r = (win.residual(rho=win.rho + dr)[0] - win.residual(rho=win.rho - dr)[0]) / (2 * eps)
    np.testing.assert_allclose(numeric_r, Jr, atol=2e-4 * np.abs(Jr).max())
    weight = np.random.default_rng(2).uniform(0.2, 1.0, (n_pts, n_frames))
    Hcc, Hcr, Hrr, gc, gr = sc._normal_equations(J, Jr, r, weight, win.g)
    W = np.repeat(weight, 2, axis=1).reshape(n_pts, -1)
    Jd, jr, rr = dense.reshape(n_pts, -1, win.nc), Jr.reshape(n_pts, -1), r.reshape(n_pts, -1)
    np.testing.assert_allclose(Hcc, np.einsum("nm,nmi,nmj->ij", W, Jd, Jd), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(Hcr, np.einsum("nm,nmi,nm->ni", W, Jd, jr), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(gc, np.einsum("nm,nmi,nm->i", W, Jd, rr), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(Hrr, (W * jr * jr).sum(1) + 1e-9, rtol=1e-12)
    np.testing.assert_allclose(gr, (W * jr * rr).sum(1), rtol=1e-10, atol=1e-12)


def _projected_tracks(K: np.ndarray, yaw_deg: float, step: np.ndarray, frames: int = 10, seed: int = 3) -> np.ndarray:
    """(N, frames, 2) exact tracks of random points in front of a camera that turns by
    ``yaw_deg`` and moves by ``step`` (metres, its own axes) a frame."""
    rng = np.random.default_rng(seed)
    X = np.stack([rng.uniform(-8, 8, 600), rng.uniform(-3, 1.5, 600), rng.uniform(6, 40, 600)], axis=1)
    out, R, t = [], np.eye(3), np.zeros(3)
    c, s_ = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    dR = np.array([[c, 0.0, s_], [0.0, 1.0, 0.0], [-s_, 0.0, c]])
    for _ in range(frames):
        Xc = (X - t) @ R  # camera-to-world (R, t): world points into the camera
        p = Xc @ K.T
        out.append(p[:, :2] / p[:, 2:3])
        t, R = t + R @ step, R @ dR
    return np.stack(out, axis=1)


def test_window_turn_is_the_rotation_not_the_translation():
    """The turn test of a window (window_turn_deg): a camera driving forward and sideways
    without turning reads no turn, where the best pure rotation of its rays reads a turn of
    several degrees (the translation taken for one); a turning drive and a pure rotation
    read their true turn, under the true K and under a K 20 % off (the fit's pre-test)."""
    hw = (120, 320)
    K = intrinsics(65.0, hw)
    drift = _projected_tracks(K, 0.0, np.array([0.25, 0.0, 1.0]))
    rays = rotation_angle_deg(rotation_between_rays(drift[:, 0], drift[:, -1], K))
    assert rays > 3.0 and window_turn_deg(drift, K) < 0.3
    K_off = K.copy()
    K_off[0, 0] = K_off[1, 1] = 1.2 * K[0, 0]
    for step in (np.array([0.0, 0.0, 1.0]), np.zeros(3)):  # turning while driving; turning on the spot
        tracks = _projected_tracks(K, 1.0, step)  # 9 degrees from the first frame to the last
        assert abs(window_turn_deg(tracks, K) - 9.0) < 0.2
        assert 9.0 / 1.3 < window_turn_deg(tracks, K_off) < 9.0 * 1.1


# -------------------------------------------------------------------------- lens distortion
def test_barrel_distortion_is_detected_and_a_pinhole_camera_shows_none():
    """An 80 deg camera rendered through a barrel lens (division model, k1 = -0.106 in half
    widths: the side edges 10 % closer to the centre): the radial term is detected with the
    right sign and at least a third of its size (measured -0.071), a warning names it, and the
    focal length fitted with it is within 15 % (measured +9 %; the pinhole fit alone is
    +34 % off). The same camera without distortion: none (measured +0.016; undistorted
    renders and KITTI give up to 0.04, below the 0.06 threshold)."""
    hw = (144, 256)
    K = intrinsics(80.0, hw)
    poses = path(28, yaw_deg_per_frame=2.5)
    k1_true = -0.15 * (hw[1] / 2 / K[0, 0]) ** 2  # the renderer's k1 is in units of f
    est = estimate_intrinsics(*flows([render(T, K, hw, distortion_k1=-0.15) for T in poses]))
    assert est.observed and est.distortion == "detected"
    assert k1_true < est.distortion_k1 < k1_true / 3.0, (est.distortion_k1, k1_true)
    assert abs(est.fx / K[0, 0] - 1.0) < 0.15
    plain = estimate_intrinsics(*flows([render(T, K, hw) for T in poses]))
    assert plain.distortion == "none" and abs(plain.distortion_k1) < 0.06
    assert abs(plain.fx / K[0, 0] - 1.0) < 0.02


# ------------------------------------------------------- what does not show it: the stated prior
def test_straight_drive_keeps_the_prior_and_says_so():
    """A straight drive through the hall with a 90 deg camera (f = 0.5 w, 29 % below the
    prior): the focal length is not observed, the prior (0.7 w, principal point at the centre)
    is kept, and the reason names the missing turns."""
    hw = (128, 320)
    K, images = _drive(90.0, hw, 0.0)
    est = estimate_intrinsics(*flows(images))
    assert est.source == "prior" and not est.observed and est.confidence == 0.0
    np.testing.assert_array_equal(est.K, prior_intrinsics(hw))
    assert est.fx == pytest.approx(PRIOR_FX_RATIO * hw[1])
    assert "does not show the focal length" in est.reason and est.windows == 0
    assert math.isinf(est.sd_log_f) and est.distortion == "not checked"


@pytest.mark.parametrize("kind", ["static", "blank", "short"])
def test_static_blank_or_short_video_gives_the_prior_with_a_reason(kind):
    """A camera that does not move, a blank video and one shorter than a window: the prior,
    a reason, no NaN anywhere."""
    hw = (96, 256)
    K = intrinsics(60.0, hw)
    if kind == "static":
        images = [render(path(1)[0], K, hw)] * 16
    elif kind == "blank":
        images = [np.full(hw, 128, np.uint8)] * 16
    else:
        images = [render(T, K, hw) for T in path(6, yaw_deg_per_frame=3.0)]
    est = estimate_intrinsics(*flows(images))
    assert est.source == "prior" and not est.observed and est.reason
    assert np.all(np.isfinite(est.K))
    np.testing.assert_array_equal(est.K, prior_intrinsics(hw))
    assert "no window" in est.reason


def test_combine_windows_of_nothing_and_of_disagreeing_windows():
    """No window: the prior; windows that disagree by far more than their spread allows (a
    zoom, a broken video): the prior with the reason, not an average."""
    from savo.geometry.self_calibration import WindowCalibration

    hw = (100, 200)
    assert combine_windows([], hw).source == "prior"
    wins = [WindowCalibration(4 * i, f, 99.5, 49.5, 0.005, 8.0, 0.3, 200) for i, f in enumerate([100, 160, 250, 130, 210])]
    est = combine_windows(wins, hw, SelfCalibrationSettings())
    assert est.source == "prior" and "disagree" in est.reason
    agree = [WindowCalibration(4 * i, f, 99.5, 49.5, 0.005, 8.0, 0.3, 200) for i, f in enumerate([150, 151, 149, 150.5])]
    est = combine_windows(agree, hw, SelfCalibrationSettings())
    assert est.observed and est.fx == pytest.approx(150.1, rel=0.01)
    # a window and its reverse share their frames: two of each are two windows, not the three needed
    both = [WindowCalibration(4 * i, f, 99.5, 49.5, 0.005, 8.0, 0.3, 200, frames=12, reverse=r)
            for i, f in enumerate([150, 151]) for r in (False, True)]
    est = combine_windows(both, hw, SelfCalibrationSettings())
    assert est.source == "prior" and "3 needed" in est.reason
    assert combine_windows(both + [dataclasses.replace(both[0], first_frame=8)], hw, SelfCalibrationSettings()).observed


def test_each_turn_counts_once_however_many_windows_it_has():
    """Ten overlapping windows of one turn at f 100 and two of a later turn at 102, all with the
    same formal deviation: the windows of a turn share their frames and flow errors, so the
    answer is the mean over the two turns (101.0), not over the twelve windows (100.3)."""
    from savo.geometry.self_calibration import WindowCalibration

    first = [WindowCalibration(4 * i, 100.0, 99.5, 49.5, 0.005, 8.0, 0.3, 200) for i in range(10)]
    later = [WindowCalibration(100 + 4 * i, 102.0, 99.5, 49.5, 0.005, 8.0, 0.3, 200) for i in range(2)]
    est = combine_windows(later + first, (100, 200), SelfCalibrationSettings())  # in any order
    assert est.observed and est.windows == 12
    assert est.fx == pytest.approx(math.sqrt(100.0 * 102.0), rel=1e-9)


# ------------------------------------------------------------------------------------ pieces
def test_chain_tracks_follow_a_constant_flow_and_drop_inconsistent_points():
    """A constant flow of (1.5, 0.5) px a frame carries every grid point by that much a
    frame; points that leave the image are dropped; a backward flow that disagrees drops all."""
    h, w = 40, 64
    fw = np.zeros((h, w, 2), np.float32)
    fw[..., 0], fw[..., 1] = 1.5, 0.5
    bw = -fw
    tr = chain_tracks([fw, fw, fw], [bw, bw, bw], step=8)
    assert tr.shape[1:] == (4, 2) and len(tr) > 0
    np.testing.assert_allclose(tr[:, 3] - tr[:, 0], np.tile([4.5, 1.5], (len(tr), 1)), atol=1e-5)
    assert tr[:, 3, 0].max() <= w - 1 and len(tr) < (h // 8) * (w // 8)  # the right column left the image
    assert len(chain_tracks([fw], [fw], step=8)) == 0  # forward-backward inconsistent
    with pytest.raises(ValueError, match="one size"):
        chain_tracks([fw], [bw[:, :10]])
    with pytest.raises(ValueError, match="tracks must be"):
        calibrate_window(np.zeros((10, 2, 2)), (h, w))


def test_every_window_is_tracked_forward_and_back_from_its_last_frame():
    """window_tracks gives each window twice: forward from its first frame, and from its last
    frame back through the backward flows (the first frame named is the earliest the tracks
    cover, their frames in reverse order); a constant flow of (1.5, 0.5) px a frame is found
    both ways, and a gradient is needed for every frame (the reverse tracks start on the last)."""
    h, w = 40, 64
    fw = np.zeros((h, w, 2), np.float32)
    fw[..., 0], fw[..., 1] = 1.5, 0.5
    bw = -fw
    st = SelfCalibrationSettings(window=4, stride=2, min_tracks=5, min_motion_px=0.5)
    grads = [np.full((h, w), 10.0, np.float32) for _ in range(7)]
    windows = window_tracks([fw] * 6, [bw] * 6, grads, st)
    assert [(win.first_frame, win.reverse) for win in windows] == [(0, False), (0, True), (2, False), (2, True)]
    for win in windows:
        step = -1.0 if win.reverse else 1.0
        np.testing.assert_allclose(win.tracks[:, -1] - win.tracks[:, 0], np.tile([4.5 * step, 1.5 * step], (len(win.tracks), 1)), atol=1e-5)
    back = windows[1].tracks
    assert np.all(back[:, 0] % 8 == 4)  # the grid of the window's last frame
    with pytest.raises(ValueError, match="a gradient per frame"):
        window_tracks([fw] * 6, [bw] * 6, grads[:6], st)


def test_prior_and_settings_check_their_arguments():
    np.testing.assert_allclose(prior_intrinsics((370, 1226)), [[858.2, 0, 612.5], [0, 858.2, 184.5], [0, 0, 1]])
    with pytest.raises(ValueError, match="image_hw"):
        prior_intrinsics((1, 10))
    with pytest.raises(ValueError, match="window"):
        SelfCalibrationSettings(window=2)


# -------------------------------------------------------------------------------- real frames
def test_kitti_07_second_turn_focal_within_3_percent(kitti_data):
    """The second turn of real KITTI seq 07 (frames 112-159, about 40 deg), at the engine's
    geometry resolution (0.4 of 1226x370): fx within 3 % of calib.txt's (measured -0.6 %,
    the whole sequence -1.5 %: docs/experiments/real_video.md), and cx nearer the truth than
    the image centre is."""
    from savo.geometry import resize_intrinsics
    from savo.io.kitti import intrinsics_from_calib

    seq = kitti_data / "kitti_odometry" / "sequences" / "07"
    paths = sorted((seq / "image_0").glob("*.png"))[112:160]
    if len(paths) < 48:
        pytest.skip(f"seq 07 frames 112-159 not found under {seq}")
    K = np.asarray(resize_intrinsics(np.asarray(intrinsics_from_calib(seq / "calib.txt", "image_0")), (370, 1226), (148, 490)))
    images = [cv2.resize(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), (490, 148), interpolation=cv2.INTER_AREA) for p in paths]
    est = estimate_intrinsics(*flows(images))
    assert est.observed
    assert abs(est.fx / K[0, 0] - 1.0) < 0.03, (est.fx, K[0, 0])
    # KITTI's principal point lies 4.2 px (at this size) left of the centre: the turn finds part of it
    centre = (490 - 1) / 2
    assert est.principal_point == "horizontal" and abs(est.K[0, 2] - K[0, 2]) < 0.75 * abs(centre - K[0, 2]), (est.K, K)
