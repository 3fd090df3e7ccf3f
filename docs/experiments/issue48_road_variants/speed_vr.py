import sys, time
import numpy as np
sys.path.insert(0, "/work/wt-issue48/benchmarks")
from real_kitti_vo import data_root
from savo import weights
from savo.infer.engine.odometry import Odometry
from savo.infer.engine.threads import give_geometry_a_core
from savo.io.kitti import intrinsics_from_calib, read_image
seq = data_root() / "sequences" / "07"
files = sorted((seq / "image_0").glob("*.png"))[:55]
frames = [read_image(f) for f in files]
K = np.asarray(intrinsics_from_calib(seq / "calib.txt", "image_0"), np.float64)
from savo.infer.engine.geometric_pose import GeometricPoseSettings as S
cfgs = {"default": ({}, None), "460 vr5": ({"camera_height": 1.65}, None), "460 vr1": ({"camera_height": 1.65}, 1),
        "460 vr0": ({"camera_height": 1.65}, 0), "400 vr0": ({"camera_height": 1.65, "geometry": S(road_width=400)}, 0)}
with give_geometry_a_core():
    for rnd in range(3):
        E = {k: Odometry.from_checkpoint(weights.default_checkpoint(), K=K, **kw) for k, (kw, _) in cfgs.items()}
        cpu = {k: [] for k in E}
        for i, f in enumerate(frames):
            for k, e in E.items():
                e.process(f)
                if i == 0 and cfgs[k][1] is not None:
                    v = cfgs[k][1]
                    vr, stride = (v, None) if isinstance(v, int) else v
                    e._geometry.road._forward.setVariationalRefinementIterations(vr)
                    if stride: e._geometry.road._forward.setPatchStride(stride)
        out = []
        for k, e in E.items():
            e.close(); m = e.median_timings(skip_first=5)
            out.append(f"{k}: total {m['total']:.1f} geo {m['geometry']:.1f} road {m['road']:.1f} scale {m['scale']:.1f}")
        d = E["default"].median_timings(skip_first=5)["total"]
        print(" | ".join(out), " ratios:", " ".join(f"{E[k].median_timings(skip_first=5)['total']/d:.3f}" for k in E), flush=True)
