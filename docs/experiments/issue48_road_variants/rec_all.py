import sys, pickle
sys.path.insert(0, "/tmp/i48")
from variants import *
from steps import record
V = {
    "native": variant(road_native),
    "native_fwd": variant(make_scaled(1.0, forward_only=True)),
    "c0.75": variant(make_scaled(0.75)),
    "c0.75_fwd": variant(make_scaled(0.75, forward_only=True)),
    "c0.6": variant(make_scaled(0.6)),
    "c0.5": variant(make_scaled(0.5)),
    "uf1": variant(make_scaled(1.0, preset="ultrafast")),
    "poseflow": variant(road_pose_flow),
}
names = sys.argv[1:] or list(V)
for n in names:
    out = {s: record(s, V[n]) for s in ("07", "06")}
    pickle.dump(out, open(f"/tmp/i48/rec_{n}.pkl", "wb"))
    print(n, flush=True)
