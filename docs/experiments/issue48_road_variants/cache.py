"""Cache per-frame network outputs (depth, net T) of the default geometric run, and grey frames."""
import sys
from pathlib import Path
import numpy as np
sys.path.insert(0, "/work/wt-issue48/benchmarks")
from real_kitti_vo import data_root
from savo import weights
from savo.infer.engine.odometry import Odometry
from savo.infer.engine import geometric_pose as gp
from savo.io.kitti import intrinsics_from_calib, read_image
from savo.data.flow import to_grey

rec = []
orig = gp.GeometricPose.decide
def decide(self, obs, depth_new, network_T):
    rec.append((np.array(depth_new, np.float32), np.array(network_T, np.float64)))
    return orig(self, obs, depth_new, network_T)
gp.GeometricPose.decide = decide
for seq in sys.argv[1:]:
    rec.clear()
    d = data_root() / "sequences" / seq
    files = sorted((d / "image_0").glob("*.png"))
    K = np.asarray(intrinsics_from_calib(d / "calib.txt", "image_0"), np.float64)
    eng = Odometry.from_checkpoint(weights.default_checkpoint(), K=K)
    greys = []
    for f in files:
        img = read_image(f)
        greys.append(to_grey(img))
        eng.process(img)
    traj = np.stack(eng.trajectory) if hasattr(eng, "trajectory") else None
    eng.close()
    np.savez(f"/tmp/i48/cache_{seq}.npz", greys=np.stack(greys), depth=np.stack([r[0] for r in rec]),
             netT=np.stack([r[1] for r in rec]), K=K, traj=traj, depth_scale=eng.depth_scale)
    print(seq, len(greys), len(rec), eng.depth_scale)
