import sys, time
import numpy as np
sys.path.insert(0, "/work/wt-issue48/benchmarks")
from real_kitti_vo import data_root, evaluate
from savo.io.poses import read_trajectory
from savo.infer.engine.geometric_pose import GeometricPose, GeometricPoseSettings
C = {}
FIT = []
import savo.infer.engine.road_scale as rsm
_orig = rsm.RoadScale.step_metres
def _timed(self, tr, T):
    t0 = time.thread_time(); r = _orig(self, tr, T); FIT.append(time.thread_time() - t0); return r
rsm.RoadScale.step_metres = _timed
def run(seq, settings=None, tweak=None):
    if seq not in C:
        c = np.load(f"/tmp/i48/cache_{seq}.npz")
        gt = read_trajectory(data_root() / "poses" / f"{seq}.txt").poses
        C[seq] = (c, np.linalg.inv(gt[0]) @ gt[: len(c["greys"])])
    c, gt = C[seq]
    g = GeometricPose(c["K"], c["greys"][0].shape, settings or GeometricPoseSettings(), 1.65)
    if tweak: tweak(g.road._forward)
    FIT.clear()
    poses = [np.eye(4)]; rms = []
    for i, grey in enumerate(c["greys"]):
        obs = g.observe(grey); t0 = time.thread_time(); road = g.track_road(grey); rms.append(time.thread_time() - t0)
        if obs is None: continue
        poses.append(poses[-1] @ g.decide(obs, c["depth"][i - 1], c["netT"][i - 1], road).T_prev_new)
    r = evaluate(gt, np.stack(poses), True)
    return f"{seq}: path {100*r['path_error']:+.2f}% ATE {r['ate_sim3']:.3f} snip {r['snippet']['ate_mean']:.4f}/{np.degrees(r['snippet']['re_mean']):.3f} road cpu {1000*np.median(rms[1:]):.1f} fit {1000*np.median(FIT):.2f}"
def show(name, **kw):
    print(f"{name:<26}", " | ".join(run(s, **kw) for s in ("07", "06")), flush=True)
if __name__ == "__main__":
    def tw(vr=None, stride=None, it=None):
        def f(d):
            if vr is not None: d.setVariationalRefinementIterations(vr)
            if stride is not None: d.setPatchStride(stride)
            if it is not None: d.setGradientDescentIterations(it)
        return f
    S = GeometricPoseSettings
    V = {"460 medium": {}, "460 vr0": dict(tweak=tw(0)), "460 vr0 s4": dict(tweak=tw(0, 4)), "460 s4": dict(tweak=tw(None, 4)),
         "460 vr2 it12": dict(tweak=tw(2, None, 12)), "400 vr0": dict(settings=S(road_width=400), tweak=tw(0)),
         "520 vr0 s4": dict(settings=S(road_width=520), tweak=tw(0, 4)), "613 vr0 s4": dict(settings=S(road_width=613), tweak=tw(0, 4)),
         "460 vr1": dict(tweak=tw(1)), "cur": {}, "grid12": dict(settings=S(road_grid_step=12)), "grid10": dict(settings=S(road_grid_step=10)), "320": dict(settings=S(road_width=320)), "400 below0.2": dict(settings=S(road_below_centre=0.2)), "360": dict(settings=S(road_width=360)), "400 hw0.2": dict(settings=S(road_half_width=0.2)), "400 vr2": dict(settings=S(road_width=400), tweak=tw(2)), "400 vr1": dict(settings=S(road_width=400), tweak=tw(1)), "460 vr0 it12": dict(tweak=tw(0, None, 12)), "400 vr0 it16": dict(settings=S(road_width=400), tweak=tw(0, None, 16)),
         "520 vr0 it12": dict(settings=S(road_width=520), tweak=tw(0, None, 12)), "460 vr0 it16 epi0.7": dict(settings=S(road_epipolar_px=0.7), tweak=tw(0, None, 16)), "460 vr0 it16": dict(tweak=tw(0, None, 16))}
    for n, kw in V.items():
        if not sys.argv[1:] or n in sys.argv[1:]:
            show(n, **kw)
