import time, numpy as np, cv2
cv2.setNumThreads(1)
c = np.load("/tmp/i48/cache_07.npz")
G = c["greys"][:80]
def dis(fs, vr=None, stride=None, it=None):
    d=cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM); d.setFinestScale(fs)
    if vr is not None: d.setVariationalRefinementIterations(vr)
    if stride: d.setPatchStride(stride)
    if it: d.setGradientDescentIterations(it)
    return d
small = lambda g, hw: cv2.resize(g, (hw[1], hw[0]), interpolation=cv2.INTER_AREA)
crop = lambda g: np.ascontiguousarray(g[228:370, 295:908])
cfg = {"pose flow 490x148 (one direction)": (dis(1), (148, 490), False),
       "road 613x142 fs0 (today, one dir)": (dis(0), None, True),
       "road 460x107 vr5": (dis(0), (107, 460), True),
       "road 460x107 vr1": (dis(0, 1), (107, 460), True),
       "road 460x107 vr0": (dis(0, 0), (107, 460), True),
       "road 400x93 vr0": (dis(0, 0), (93, 400), True),
       "road 460x107 vr0 s4": (dis(0, 0, 4), (107, 460), True),
       "road 460x107 vr0 it16": (dis(0, 0, None, 16), (107, 460), True),
       "road 460x107 vr0 it12": (dis(0, 0, None, 12), (107, 460), True),
       "road 520x121 vr0 it12": (dis(0, 0, None, 12), (121, 520), True),
       "road 400x93 vr2": (dis(0, 2), (93, 400), True),
       "road 400x93 vr1": (dis(0, 1), (93, 400), True),
       "road 400x93 vr0 it16": (dis(0, 0, None, 16), (93, 400), True)}
ts = {k: [] for k in cfg}
for i in range(1, len(G)):
    for k, (d, hw, cr) in cfg.items():
        a, b = (crop(G[i-1]), crop(G[i])) if cr else (G[i-1], G[i])
        t0 = time.thread_time()
        if hw: a, b = small(a, hw), small(b, hw)
        d.calc(a, b, None)
        ts[k].append(1000 * (time.thread_time() - t0))
base = np.median(ts["pose flow 490x148 (one direction)"])
for k in cfg: print(f"{k:<36} cpu {np.median(ts[k]):6.2f} ms  ({np.median(ts[k])/base:.2f}x)")
