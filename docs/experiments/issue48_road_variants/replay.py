"""Replay the geometric stage on cached network outputs; evaluate metric path and ATE."""
import sys, time
from pathlib import Path
import numpy as np
sys.path.insert(0, "/work/wt-issue48/benchmarks")
from real_kitti_vo import data_root, evaluate
from savo.io.poses import read_trajectory
from savo.infer.engine.geometric_pose import GeometricPose, GeometricPoseSettings

def load(seq):
    c = np.load(f"/tmp/i48/cache_{seq}.npz")
    gt = read_trajectory(data_root() / "poses" / f"{seq}.txt").poses
    gt = np.linalg.inv(gt[0]) @ gt[: len(c["greys"])]
    return c, gt

def replay(seq, make=None, camera_height=1.65, settings=None, cache={}):
    if seq not in cache:
        cache[seq] = load(seq)
    c, gt = cache[seq]
    g = (make or GeometricPose)(c["K"], c["greys"][0].shape, settings or GeometricPoseSettings(), camera_height)
    poses = [np.eye(4)]
    ms, srcs = [], {}
    for i, grey in enumerate(c["greys"]):
        obs = g.observe(grey)
        if obs is None:
            continue
        ms.append(obs.ms)
        step = g.decide(obs, c["depth"][i - 1], c["netT"][i - 1])
        srcs[step.length_source] = srcs.get(step.length_source, 0) + 1
        poses.append(poses[-1] @ step.T_prev_new)
    traj = np.stack(poses)
    r = evaluate(gt, traj, camera_height is not None)
    return dict(path=None if r["path_error"] is None else 100 * r["path_error"], ate=r["ate_sim3"],
                snip=r["snippet"]["ate_mean"], re=np.degrees(r["snippet"]["re_mean"]), ms=float(np.median(ms)),
                src=srcs, traj=traj)

def show(name, seqs=("07", "06"), **kw):
    out = []
    for s in seqs:
        r = replay(s, **kw)
        out.append(f"{s}: path {r['path']:+.2f}% ATE {r['ate']:.3f} snip {r['snip']:.4f}/{r['re']:.3f} geo {r['ms']:.1f}ms {r['src']}")
    print(f"{name:<30}", " | ".join(out), flush=True)

if __name__ == "__main__":
    for s in ("07", "06"):
        r = replay(s)
        tag = "cameraheight_1.65"
        base = read_trajectory(Path(f"/tmp/i48_base/{s}_{tag}/trajectory_kitti.txt")).poses
        print(s, "max diff vs savo infer:", np.abs(base - r["traj"]).max())
    show("baseline")
