import numpy as np, cv2
cv2.setNumThreads(1)
c = np.load("/tmp/i48/cache_07.npz")
G = c["greys"]
def dis(fs, p="MEDIUM"):
    d=cv2.DISOpticalFlow_create(getattr(cv2,'DISOPTICAL_FLOW_PRESET_'+p)); d.setFinestScale(fs); return d
crop = lambda g: np.ascontiguousarray(g[229:370, 306:919])
small = lambda g, s: cv2.resize(g, (round(g.shape[1]*s), round(g.shape[0]*s)), interpolation=cv2.INTER_AREA)
d0 = dis(0)
rows = np.arange(0, 141, 10)
for s, fs in [(0.4, 1), (0.4, 0), (0.6, 0), (0.75, 0), (1.0, 1)]:
    d = dis(fs)
    ratios = []
    for i in range(20, 140, 10):
        a, b = crop(G[i-1]), crop(G[i])
        f0 = d0.calc(a, b, None)
        fs_ = d.calc(small(a, s), small(b, s), None) / s if s != 1 else d.calc(a, b, None)
        fs_ = cv2.resize(fs_, (f0.shape[1], f0.shape[0]), interpolation=cv2.INTER_LINEAR)
        m0 = np.linalg.norm(f0, axis=2); m1 = np.linalg.norm(fs_, axis=2)
        ratios.append([np.median(m1[r:r+10, 150:460]) / np.median(m0[r:r+10, 150:460]) for r in rows])
        if s == 0.4 and fs == 1 and i == 60:
            print("native flow magnitude by row:", " ".join(f"{np.median(m0[r:r+10,150:460]):.1f}" for r in rows))
    print(f"scale {s} fs {fs}: flow ratio by row band", " ".join(f"{x:.3f}" for x in np.median(ratios, 0)))
