import sys; sys.path.insert(0, "tests/infer")
import numpy as np
from two_view_scenes import CAMERA_HEIGHT, HW, K, depth_of, pose, render
from savo.infer.engine.geometric_pose import GeometricPose
for vr in (0, 1, 2, 5):
    stage = GeometricPose(K, HW, None, CAMERA_HEIGHT)
    stage.road._forward.setVariationalRefinementIterations(vr)
    out = []
    for T in [pose(z=0.8 * i) for i in range(6)]:
        g = render(T)[..., 0]
        obs, road = stage.observe(g), stage.track_road(g)
        if obs is not None:
            out.append(stage.road.step_metres(road, obs.pose.T_prev_new))
            stage.decide(obs, depth_of(T) * 0.03, np.eye(4), road)
    print(vr, np.round(out, 3), round(stage.metric_factor * 0.03, 4))
