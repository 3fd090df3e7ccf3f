import sys, pickle, bisect
import numpy as np
sys.path.insert(0, "/tmp/i48")
from steps import combine, score
from savo.eval.kitti_odometry_metrics import trajectory_distances
AG = 1.4

def today(state, r):
    f = state.setdefault("f", [])
    L, road = r["length"], r["road_m"]
    fac = (lambda: None if not f else float(np.median(f)))
    if road is not None and L > 0:
        ok = fac() is None or 1/AG <= road / (fac() * L) <= AG
        bisect.insort(f, road / L)
        if ok: return road
    return L * fac() if fac() is not None else L

def carry(b=1.0, every=1, use_rel=False, gate=True):
    def rule(state, r):
        i = state["i"] = state.get("i", 0) + 1
        f = state.setdefault("f", [])
        L, road = r["length"], r["road_m"]
        if i % every: road = None
        prev = state.get("m")
        if prev is None:
            carried = None
        elif use_rel and r["rel"] is not None:
            carried = prev * r["rel"]
        else:
            carried = state["cf"] * L
        med = float(np.median(f)) if f else None
        if road is not None and L > 0:
            ok = med is None or not gate or 1/AG <= road / (med * L) <= AG
            bisect.insort(f, road / L)
            if ok:
                m = road if carried is None else float(np.exp((1 - b) * np.log(carried) + b * np.log(road)))
            else:
                m = carried if carried is not None else L * float(np.median(f))
        else:
            m = carried if carried is not None else (L * med if med else L)
        state["m"], state["cf"] = m, m / L
        return m
    return rule

def run(name, rule, label):
    recs = pickle.load(open(f"/tmp/i48/rec_{name}.pkl", "rb"))
    out = []
    for s in ("07", "06"):
        r, gt = recs[s]
        sc = score(combine(r, rule), gt)
        out.append(f"{s}: {sc['path']:+6.2f}% ATE {sc['ate']:.3f} snip {sc['snip']:.4f}")
    print(f"{name:<10} {label:<28}", " | ".join(out), flush=True)

if __name__ == "__main__":
    names = sys.argv[1:]
    for n in names:
        run(n, today, "today's rule")
        for b in (1.0, 0.5, 0.3, 0.15):
            run(n, carry(b), f"carry cf b={b}")
            run(n, carry(b, use_rel=True), f"carry rel b={b}")
