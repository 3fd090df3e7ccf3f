"""savo.infer.engine.road_scale: the metric step lengths from the road, on the ray-cast world."""

import numpy as np
import pytest

from savo.infer.engine.geometric_pose import GeometricPoseSettings
from savo.infer.engine.road_scale import RoadScale
from two_view_scenes import CAMERA_HEIGHT, HW, K, pose, render


def _unit(T: np.ndarray) -> np.ndarray:
    T = T.copy()
    T[:3, 3] /= np.linalg.norm(T[:3, 3])
    return T


@pytest.mark.parametrize("step_m", [0.5, 1.0])
def test_the_guided_road_flow_measures_the_steps_better_than_the_frames_as_they_are(step_m):
    """From the second pair on the previous frame is warped by the last road fit's plane
    before the flow: its steps against each pair measured on its own (a fresh RoadScale,
    no guide), given the true poses. A large step (1 m at 220 px focal length: near-road
    flows of 20-40 px) is where the unguided flow reads short or fails."""
    poses = [pose(z=step_m * i) for i in range(9)]
    greys = [render(T)[..., 0] for T in poses]
    settings = GeometricPoseSettings()
    stream = RoadScale(K, HW, settings, CAMERA_HEIGHT)
    guided, alone = [], []
    for i, grey in enumerate(greys):
        track = stream.track(grey)
        if track is None:
            continue
        T = _unit(np.linalg.inv(poses[i - 1]) @ poses[i])
        guided.append(stream.step_metres(track, T))
        single = RoadScale(K, HW, settings, CAMERA_HEIGHT)
        single.track(greys[i - 1])
        alone.append(single.step_metres(single.track(grey), T))
    # Pairs 3.. (the guide needs one fitted pair before it; at 1 m the first two have no fit).
    err = lambda lengths: np.array([np.inf if m is None else abs(m / step_m - 1.0) for m in lengths[2:]])  # noqa: E731
    assert np.mean(err(guided)) < 0.025
    assert np.mean(err(guided)) < 0.7 * np.mean(np.minimum(err(alone), 1.0))


def test_a_pair_without_a_road_fit_leaves_the_next_pair_unguided():
    """The guide is the last pair's road: after a pair whose road is not fitted (here: the
    camera stood still, nothing to triangulate) the next pair's flow runs on the frames as
    they are, and measures its step as a fresh stream would."""
    poses = [pose(z=0.0), pose(z=0.5), pose(z=0.5), pose(z=1.0)]
    greys = [render(T)[..., 0] for T in poses]
    stream = RoadScale(K, HW, GeometricPoseSettings(), CAMERA_HEIGHT)
    stream.track(greys[0])
    assert stream.step_metres(stream.track(greys[1]), _unit(np.linalg.inv(poses[0]) @ poses[1])) is not None
    still = np.eye(4)
    still[2, 3] = 1.0  # a unit forward step the frames do not show
    assert stream.step_metres(stream.track(greys[2]), still) is None
    last = stream.step_metres(stream.track(greys[3]), _unit(np.linalg.inv(poses[2]) @ poses[3]))
    fresh = RoadScale(K, HW, GeometricPoseSettings(), CAMERA_HEIGHT)
    fresh.track(greys[2])
    assert last == pytest.approx(fresh.step_metres(fresh.track(greys[3]), _unit(np.linalg.inv(poses[2]) @ poses[3])), rel=1e-9)
