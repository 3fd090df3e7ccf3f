"""The keyframe refinement (savo.infer.engine.refinement) on the ray-cast world with exact
poses: online steps with injected rotation errors come out with less drift, a standstill
and a pure rotation keep their (zero) translation, a failed or worse measurement keeps the
online steps and is counted."""

from __future__ import annotations

import numpy as np
import pytest

from savo.geometry.keyframes import chain, so3_exp
from savo.geometry.two_view import rotation_angle_deg
from savo.infer.engine.geometric_pose import texture_gradient
from savo.infer.engine.refinement import KeyframePair, KeyframeRefinement, RefinementSettings
from two_view_scenes import K, pose, render

GAP = RefinementSettings().gap  # frames from one keyframe to the next


def _grey(cam_to_world: np.ndarray) -> np.ndarray:
    return render(cam_to_world)[..., 0].copy()


def _run(truth: np.ndarray, steps: np.ndarray, settings: RefinementSettings | None = None):
    """The refined steps of a stream of renders at the camera-to-world poses ``truth`` whose
    online steps are ``steps`` (len(truth) - 1), and the refinement (its counts)."""
    ref = KeyframeRefinement(K, settings)
    out, stretch = [], []
    for i, T in enumerate(truth):
        if i > 0:
            stretch.append(steps[i - 1])
        if ref.tick():
            g = _grey(T)
            pair = ref.observe(g, texture_gradient(g))
            if pair is not None:
                refined, _ = ref.close(np.stack(stretch), pair)
                out.extend(refined)
                stretch = []
    out.extend(stretch)
    return np.stack(out), ref


def _exact_steps(truth: np.ndarray) -> np.ndarray:
    return np.stack([np.linalg.inv(a) @ b for a, b in zip(truth[:-1], truth[1:])])


def _drift_deg(truth: np.ndarray, steps: np.ndarray) -> float:
    """Rotation error of the last pose chained from ``steps`` (started at the truth's first)."""
    return rotation_angle_deg((truth[0] @ chain(steps))[:3, :3].T @ truth[-1][:3, :3])


def test_injected_rotation_errors_come_out_with_less_drift():
    """A drive that turns 0.4 deg a frame, 0.4 m a frame, with 0.06 deg of pitch bias and 0.03
    deg of noise put into each online step: three keyframe stretches (9 steps at a gap of
    3) drift about 0.6 deg. Each keyframe pair of the world is measured within a few
    hundredths of a degree, so the refined chain must end at most a third as far off (the
    margin covers the renders' own measurement error)."""
    truth = np.stack([pose(yaw_deg=0.4 * i, z=0.4 * i) for i in range(3 * GAP + 1)])
    rng = np.random.default_rng(3)
    steps = _exact_steps(truth)
    for T in steps:
        T[:3, :3] = T[:3, :3] @ so3_exp(np.radians([0.06, 0.0, 0.0] + rng.normal(0.0, 0.03, 3)))
    refined, ref = _run(truth, steps)
    before, after = _drift_deg(truth, steps), _drift_deg(truth, refined)
    assert before > 0.4
    assert after < before / 3, (before, after)
    assert ref.counts["refined"] == 3
    # the lengths are the online ones: the refinement never touches the scale
    np.testing.assert_allclose(np.linalg.norm(refined[:, :3, 3], axis=1), np.linalg.norm(steps[:, :3, 3], axis=1), rtol=1e-12)


def test_a_standstill_stays_put():
    """The same view five times (a car at a red light) with online steps that are exact
    identities: every stretch is ``stationary`` and the chain does not move or turn."""
    truth = np.stack([pose(z=2.0)] * (2 * GAP + 1))
    steps = _exact_steps(truth)
    refined, ref = _run(truth, steps)
    assert ref.counts == {"stationary": 2}
    np.testing.assert_array_equal(refined, steps)


def test_a_pure_rotation_keeps_its_zero_translation():
    """Yawing on the spot 0.4 deg a frame, online steps with 0.1 deg too much yaw each and no
    translation: the refined steps turn by the true amount (DIS measures this world's pure
    rotations within 5 %: 0.06 deg for a keyframe pair's 1.2 deg, so two stretches end
    within 0.12 deg, against the online 0.6) and still translate by exactly nothing (no
    scale is made up or lost)."""
    truth = np.stack([pose(yaw_deg=0.4 * i, z=1.0) for i in range(2 * GAP + 1)])
    steps = _exact_steps(truth)
    for T in steps:
        T[:3, :3] = T[:3, :3] @ so3_exp(np.radians([0.0, 0.1, 0.0]))
    refined, ref = _run(truth, steps)
    assert ref.counts["refined"] == 2
    assert np.all(refined[:, :3, 3] == 0.0)
    assert _drift_deg(truth, steps) > 0.55 and _drift_deg(truth, refined) < 0.12


def test_a_blank_keyframe_keeps_the_online_steps():
    """A blank (textureless) frame has no points to measure: ``no_pose``, the steps unchanged."""
    ref = KeyframeRefinement(K)
    g = _grey(pose())
    assert ref.tick() and ref.observe(g, texture_gradient(g)) is None
    blank = np.full_like(g, 128)
    assert not any(ref.tick() for _ in range(GAP - 1)) and ref.tick()
    pair = ref.observe(blank, texture_gradient(blank))
    steps = np.stack([pose(z=0.4)] * GAP)
    refined, outcome = ref.close(steps, pair)
    assert outcome == "no_pose" and np.array_equal(refined, steps) and ref.counts == {"no_pose": 1}


@pytest.mark.parametrize("off_deg, expected", [(0.3, "worse"), (2.0, "large_correction")])
def test_a_wrong_measurement_keeps_the_online_steps(off_deg, expected):
    """A keyframe pair whose measured rotation is off (0.3 deg: below the correction bound,
    but it explains the pair's points worse than the exact online steps; 2 deg: above the
    bound) keeps the online steps, and the outcome is counted."""
    truth = np.stack([pose(yaw_deg=0.4 * i, z=0.4 * i) for i in range(GAP + 1)])
    steps = _exact_steps(truth)
    ref = KeyframeRefinement(K)
    g0, g1 = _grey(truth[0]), _grey(truth[-1])
    assert ref.tick()
    ref.observe(g0, texture_gradient(g0))
    assert [ref.tick() for _ in range(GAP)][-1]
    pair = ref.observe(g1, texture_gradient(g1))
    assert pair.T_prev_new is not None
    wrong = pair.T_prev_new.copy()
    wrong[:3, :3] = wrong[:3, :3] @ so3_exp(np.radians([off_deg, 0.0, 0.0]))
    refined, outcome = ref.close(steps, KeyframePair(pair.p_prev, pair.p_new, pair.median_flow_px, wrong, 0.0))
    assert outcome == expected and np.array_equal(refined, steps) and ref.counts == {expected: 1}


def test_settings_are_checked():
    with pytest.raises(ValueError, match="gap"):
        RefinementSettings(gap=0)
    with pytest.raises(ValueError, match="max_correction_deg"):
        RefinementSettings(max_correction_deg=0.0)


def test_the_engine_hands_out_every_frame_once_in_order(tiny_ckpt):
    """``Odometry`` on renders of a turning drive: the refined steps come out a keyframe
    stretch late, every frame exactly once and in order (the first frame's identity
    first), and after :meth:`flush_refinement` the refined trajectory has one pose a frame;
    its rotations drift no more than the online ones (here the online ones are already
    good: the margin is 0.05 deg, the world's measurement error over two stretches)."""
    import savo

    n = 2 * GAP + 3  # two stretches and two frames after the last keyframe
    truth = [pose(yaw_deg=0.4 * i, z=0.4 * i) for i in range(n)]
    vo = savo.Odometry.from_checkpoint(tiny_ckpt, K=K)
    seen = []
    for T in truth:
        r = vo.process(render(T))
        assert all(i <= r.index for i, _ in r.refined)
        seen.extend(r.refined)
    seen.extend(vo.flush_refinement())
    vo.close()
    assert [i for i, _ in seen] == list(range(n))
    refined = vo.refined_trajectory
    assert refined.shape == (n, 4, 4) and sum(vo.refine_counts.values()) == 2
    online_err = rotation_angle_deg(vo.trajectory[-1][:3, :3].T @ truth[-1][:3, :3])
    refined_err = rotation_angle_deg(refined[-1][:3, :3].T @ truth[-1][:3, :3])
    assert refined_err <= online_err + 0.05, (online_err, refined_err)
    off = savo.Odometry.from_checkpoint(tiny_ckpt, K=K, refine=False)
    for T in truth[:3]:
        off.process(render(T))
    off.flush_refinement()
    off.close()
    np.testing.assert_array_equal(off.refined_trajectory, off.trajectory)  # no refinement: the online one
