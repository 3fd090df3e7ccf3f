"""savo.geometry.depth_fusion: dense triangulation and fusion on a ray-cast world with exact
depth, poses and flows (a road 1.5 m below the camera, a wall 30 m ahead, a box standing on
the road that can move)."""

import numpy as np
import pytest

from savo.geometry import depth_fusion as dfu

HW = (128, 384)
K = np.array([[220.0, 0.0, 191.5], [0.0, 220.0, 50.0], [0.0, 0.0, 1.0]])
ROAD_Y, WALL_Z = 1.5, 30.0
BOX = (1.0, 3.0, -0.5, 1.5, 12.0)  # x0, x1, y0, y1 (world, y down), z of its front face at time 0


def _pose(z: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    a = np.radians(yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    T[2, 3] = z
    return T


def _cast(cam_to_world: np.ndarray, box_shift: np.ndarray):
    """(depth (H, W), box mask (H, W)) of the world seen from ``cam_to_world``, the box moved by ``box_shift``."""
    h, w = HW
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T  # z = 1 in the camera
    d = rays @ cam_to_world[:3, :3].T
    o = cam_to_world[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        s_road = np.where(d[..., 1] > 1e-9, (ROAD_Y - o[1]) / d[..., 1], np.inf)
        s_wall = np.where(d[..., 2] > 1e-9, (WALL_Z - o[2]) / d[..., 2], np.inf)
        x0, x1, y0, y1, z0 = BOX
        bz = z0 + box_shift[2]
        s_box = np.where(d[..., 2] > 1e-9, (bz - o[2]) / d[..., 2], np.inf)
    hit = o + s_box[..., None] * d
    on_box = (hit[..., 0] >= x0 + box_shift[0]) & (hit[..., 0] <= x1 + box_shift[0]) & (hit[..., 1] >= y0) & (hit[..., 1] <= y1)
    s_box = np.where(on_box, s_box, np.inf)
    s = np.minimum(np.minimum(s_road, s_wall), s_box)
    return s, np.isfinite(s_box) & (s_box <= np.minimum(s_road, s_wall))  # rays have z = 1: s is the depth


def _flow(depth_a, box_a, T_b_a, box_motion_b_a):
    """Exact flow F(a, b) from a's depth: a static point moves by T_b_a, the box's points also by its motion."""
    h, w = HW
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    X = (np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K).T) * depth_a[..., None]
    Xb = X @ T_b_a[:3, :3].T + T_b_a[:3, 3]
    Xb = np.where(box_a[..., None], Xb + box_motion_b_a, Xb)  # the motion in b's axes
    q = Xb @ K.T
    return np.stack([q[..., 0] / q[..., 2] - u, q[..., 1] / q[..., 2] - v], -1).astype(np.float32)


def _pair(pose_prev, pose_cur, box_prev=(0, 0, 0), box_cur=(0, 0, 0), noise_px=0.0, seed=0):
    """(flow_cur_prev, flow_prev_cur, T_prev_cur, true depth of cur, box mask of cur)."""
    box_prev, box_cur = np.asarray(box_prev, float), np.asarray(box_cur, float)
    d_prev, m_prev = _cast(pose_prev, box_prev)
    d_cur, m_cur = _cast(pose_cur, box_cur)
    T_prev_cur = np.linalg.inv(pose_prev) @ pose_cur
    # The box's motion in world axes, given to the flows in the axes of the camera they go to.
    move = box_cur - box_prev
    R_cur, R_prev = pose_cur[:3, :3], pose_prev[:3, :3]
    f_cp = _flow(d_cur, m_cur, T_prev_cur, R_prev.T @ (-move) if np.any(move) else np.zeros(3))
    f_pc = _flow(d_prev, m_prev, np.linalg.inv(T_prev_cur), R_cur.T @ move if np.any(move) else np.zeros(3))
    if noise_px:
        rng = np.random.default_rng(seed)
        f_cp = f_cp + rng.normal(0, noise_px, f_cp.shape).astype(np.float32)
        f_pc = f_pc + rng.normal(0, noise_px, f_pc.shape).astype(np.float32)
    return f_cp, f_pc, T_prev_cur, d_cur.astype(np.float32), m_cur


def _network(depth: np.ndarray, units: float = 3.7, wrong: bool = True, seed: int = 0) -> np.ndarray:
    """A 'network' depth at 64x192: the truth in other units, times a smooth wrong factor and noise."""
    import cv2

    h, w = HW
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    factor = np.exp(0.25 * np.sin(2 * np.pi * u / w) + 0.4 * (v / h - 0.5)) if wrong else 1.0
    noise = np.random.default_rng(seed).normal(0, 0.03, (h, w)) if wrong else 0.0
    return cv2.resize((depth * units * factor * np.exp(noise)).astype(np.float32), (192, 64), interpolation=cv2.INTER_AREA)


def _abs_rel(pred, truth, mask=None, median_scaled=False):
    mask = np.ones(truth.shape, bool) if mask is None else mask
    p, t = pred[mask].astype(np.float64), truth[mask].astype(np.float64)
    if median_scaled:
        p = p * np.median(t) / np.median(p)
    return float(np.mean(np.abs(p - t) / t))


def _work(depth: np.ndarray) -> np.ndarray:
    """The true depth at the fusion's working size (half of HW by default)."""
    return dfu.resize_depth(depth, (HW[0] // 2, HW[1] // 2))


def test_exact_flow_triangulates_the_exact_depth_where_there_is_parallax():
    f_cp, f_pc, T, depth, _ = _pair(_pose(0.0), _pose(1.0, yaw_deg=0.5))
    tri = dfu.triangulate_flow(f_cp, f_pc, K, T)
    enough = tri.parallax_px >= 2.0
    assert enough.mean() > 0.6  # most of the image moves by 2 px or more
    rel = np.abs(tri.depth[enough] / depth[enough] - 1.0)
    assert np.nanmax(rel) < 2e-3  # exact flows: float32 rounding only
    # Exact flows are forward-backward and epipolar consistent (within float32 and bilinear reading).
    assert np.median(tri.fb_px[enough]) < 0.05 and np.median(tri.epipolar_px[enough]) < 1e-2
    sigma = dfu.triangulation_confidence(tri)
    assert np.isfinite(sigma).mean() > 0.5
    assert np.all(~np.isfinite(sigma) | (sigma >= dfu.FusionSettings().sigma_floor))


def test_the_frame_scale_brings_the_learned_depth_to_the_trajectory_units():
    f_cp, f_pc, T, depth, _ = _pair(_pose(0.0), _pose(1.0), noise_px=0.1)
    learned = _network(depth, units=3.7, wrong=False)
    res = dfu.fuse_frame(learned, f_cp, f_pc, K, T)
    assert res.scale_source == "frame"
    assert res.scale == pytest.approx(1.0 / 3.7, rel=0.02)  # a few percent: the noisy flows' triangulation


def test_fusion_beats_a_corrupted_network_on_a_static_scene_in_metres():
    prev = None
    for i in range(1, 5):
        f_cp, f_pc, T, depth, _ = _pair(_pose(0.9 * (i - 1)), _pose(0.9 * i), noise_px=0.15, seed=i)
        learned = _network(depth, seed=i)
        prev = dfu.fuse_frame(learned, f_cp, f_pc, K, T, previous=prev)
    truth = _work(depth)
    learned_err = _abs_rel(dfu.resize_depth(learned, truth.shape), truth, median_scaled=True)
    fused_err = _abs_rel(prev.depth, truth, median_scaled=True)
    written_err = _abs_rel(prev.depth, truth)  # as written: metres, the trajectory's units
    assert learned_err > 0.1  # the corruption is real: the test can fail
    assert fused_err < 0.4 * learned_err
    assert written_err < 0.06
    assert prev.coverage > 0.5 and prev.points > 1000
    assert prev.plane is not None and prev.plane.height == pytest.approx(ROAD_Y, rel=0.03)


def test_carried_measurements_fill_what_one_frame_leaves_unmeasured():
    """Frame by frame the far wall near the epipole has little parallax; carried over frames
    its measurements add up (and never make the result worse than one frame's)."""
    errs = {}
    for carry in (False, True):
        prev = None
        for i in range(1, 5):
            f_cp, f_pc, T, depth, _ = _pair(_pose(0.9 * (i - 1)), _pose(0.9 * i), noise_px=0.15, seed=i)
            prev = dfu.fuse_frame(_network(depth, seed=i), f_cp, f_pc, K, T, previous=prev if carry else None)
        errs[carry] = (_abs_rel(prev.depth, _work(depth)), prev.coverage)
    assert errs[True][0] <= errs[False][0] * 1.02
    assert errs[True][1] >= errs[False][1]


@pytest.mark.parametrize("motion", ["sideways", "oncoming"])
def test_a_moving_object_keeps_the_learned_depth(motion):
    """The box moves: 1 m a frame sideways (a car crossing at 36 km/h: most of its flow
    leaves the epipolar lines, what stays on them triangulates at a seventh of the depth) or
    3 m a frame towards the camera (along the epipolar lines: a quarter of the depth). The
    network is right there, the geometry wrong; the fused depth keeps the network's within
    5 % (both movers are further off than the max_disagreement gate, a factor e: a mover
    whose flow mimics a static point nearer than that is taken for one, see
    docs/deviations.md)."""
    step = np.array([1.0, 0.0, 0.0]) if motion == "sideways" else np.array([0.0, 0.0, -3.0])
    f_cp, f_pc, T, depth, box = _pair(_pose(0.0), _pose(1.0), box_prev=(0, 0, 0), box_cur=step, noise_px=0.1)
    assert box.sum() > 300
    learned = _network(depth, wrong=False)
    tri = dfu.triangulate_flow(f_cp, f_pc, K, T)
    tri_err = np.nanmedian(np.abs(tri.depth[box] / depth[box] - 1.0))
    assert tri_err > 0.3  # the geometry alone would be badly wrong on the box
    res = dfu.fuse_frame(learned, f_cp, f_pc, K, T)
    truth = _work(depth)
    box_w = _work(np.where(box, 1.0, 1e-3).astype(np.float32)) > 0.9  # the box's inside at the working size
    assert box_w.sum() > 50
    assert _abs_rel(res.depth, truth, box_w) < 0.05


@pytest.mark.parametrize("case", ["rotation", "standstill", "no pose"])
def test_no_parallax_keeps_the_learned_depth_at_the_last_scale(case):
    pose_cur = _pose(0.0, yaw_deg=1.0) if case == "rotation" else _pose(0.0)
    f_cp, f_pc, T, depth, _ = _pair(_pose(0.0), pose_cur, noise_px=0.05)
    learned = _network(depth, seed=3)
    res = dfu.fuse_frame(learned, f_cp, f_pc, K, None if case == "no pose" else T, fallback_scale=0.25)
    assert res.scale_source == "last" and res.scale == 0.25
    assert res.points == 0 and res.coverage == 0.0
    np.testing.assert_allclose(res.depth, dfu.resize_depth(learned, res.depth.shape) * 0.25, rtol=1e-5)
    # Without any earlier scale either: the learned depth as it is.
    res = dfu.fuse_frame(learned, f_cp, f_pc, K, T)
    assert res.scale_source == "none" and res.scale == 1.0


def test_a_pure_rotation_after_motion_keeps_the_carried_measurements():
    f_cp, f_pc, T, depth, _ = _pair(_pose(0.0), _pose(1.0), noise_px=0.1)
    first = dfu.fuse_frame(_network(depth), f_cp, f_pc, K, T)
    f_cp, f_pc, T, depth, _ = _pair(_pose(1.0), _pose(1.0, yaw_deg=1.0), noise_px=0.1)
    learned = _network(depth, seed=5)
    res = dfu.fuse_frame(learned, f_cp, f_pc, K, T, previous=first, fallback_scale=first.scale)
    assert res.scale_source == "last"
    truth = _work(depth)
    assert _abs_rel(res.depth, truth) < 0.5 * _abs_rel(dfu.resize_depth(learned, truth.shape) * first.scale, truth)


def test_no_nan_or_zero_reaches_the_output():
    rng = np.random.default_rng(1)
    f_cp, f_pc, T, depth, _ = _pair(_pose(0.0), _pose(1.0))
    learned = _network(depth)
    learned[10:20, 30:60] = np.nan
    learned[40:44, :] = 0.0
    garbage = rng.normal(0, 40, f_cp.shape).astype(np.float32)  # a flow that failed everywhere
    for a, b in ((f_cp, f_pc), (garbage, f_pc), (garbage, garbage)):
        res = dfu.fuse_frame(learned, a, b, K, T)
        assert np.all(np.isfinite(res.depth)) and np.all(res.depth > 0)
        assert np.all(np.isfinite(res.support)) and res.depth.shape == (64, 192)
        native = dfu.resize_depth(res.depth, HW)
        assert np.all(np.isfinite(native)) and np.all(native > 0)


def test_shapes_are_checked():
    f = np.zeros((16, 32, 2), np.float32)
    with pytest.raises(ValueError, match="triangulate_flow: flow_ref_cur must be a numpy array of shape \\(16, 32, 2\\)"):
        dfu.triangulate_flow(f, np.zeros((16, 30, 2), np.float32), K, np.eye(4))
    with pytest.raises(ValueError, match="fuse_frame: K"):
        dfu.fuse_frame(np.ones((8, 8), np.float32), f, f, np.eye(2), np.eye(4))
    with pytest.raises(ValueError, match="fuse_depth: the learned depth has no positive finite pixel"):
        dfu.fuse_depth(np.zeros((8, 8), np.float32), np.ones((8, 8), np.float32), np.ones((8, 8), np.float32))
    with pytest.raises(ValueError, match="work_scale"):
        dfu.FusionSettings(work_scale=2.0)
