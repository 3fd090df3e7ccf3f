"""Per-step records of a variant: unit pose, depth-unit length, relative, road metres; and combination rules."""
import sys, pickle, os
import numpy as np
sys.path.insert(0, "/tmp/i48")
from replay import load, evaluate
from savo.infer.engine.geometric_pose import GeometricPose, GeometricPoseSettings
from savo.infer.engine.road_scale import RoadScale

def record(seq, make, cache={}):
    if seq not in cache:
        cache[seq] = load(seq)
    c, gt = cache[seq]
    g = make(c["K"], c["greys"][0].shape, GeometricPoseSettings(), 1.65)
    recs = []
    orig_metric = RoadScale.metric_length
    for i, grey in enumerate(c["greys"]):
        obs = g.observe(grey)
        if obs is None:
            continue
        cap = {}
        def ml(self, length, source, road_m):
            cap.update(length=length, source=source, road_m=road_m)
            return orig_metric(self, length, source, road_m)
        RoadScale.metric_length = ml
        step = g.decide(obs, c["depth"][i - 1], c["netT"][i - 1])
        RoadScale.metric_length = orig_metric
        T = step.T_prev_new.copy()
        if step.source == "geometric":
            T[:3, 3] /= np.linalg.norm(T[:3, 3])
        recs.append(dict(T=T, src=step.source, rel=obs.relative_length, ms=obs.ms, **cap))
    return recs, gt

def combine(recs, rule):
    """rule(state, rec) -> metres of a geometric step."""
    poses = [np.eye(4)]
    state = {}
    for r in recs:
        T = r["T"].copy()
        if r["src"] == "geometric":
            T[:3, 3] *= rule(state, r)
        poses.append(poses[-1] @ T)
    return np.stack(poses)

def score(traj, gt):
    e = evaluate(gt, traj, True)
    return dict(path=100 * e["path_error"], ate=e["ate_sim3"], snip=e["snippet"]["ate_mean"])
