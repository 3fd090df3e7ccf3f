import time, numpy as np, cv2, itertools
cv2.setNumThreads(1)
c = np.load("/tmp/i48/cache_07.npz")
G = c["greys"][:30]
def t(fn, n=29):
    ts=[]
    for i in range(1,n+1):
        t0=time.perf_counter(); fn(G[i-1],G[i]); ts.append(1000*(time.perf_counter()-t0))
    return np.median(ts)
def dis(p, fs=None, it=None, vr=None):
    d=cv2.DISOpticalFlow_create(getattr(cv2,'DISOPTICAL_FLOW_PRESET_'+p))
    if fs is not None: d.setFinestScale(fs)
    if it is not None: d.setGradientDescentIterations(it)
    if vr is not None: d.setVariationalRefinementIterations(vr)
    return d
small = lambda g, s: cv2.resize(g, (round(g.shape[1]*s), round(g.shape[0]*s)), interpolation=cv2.INTER_AREA)
crop = lambda g: np.ascontiguousarray(g[229:370, 306:919])
d=dis('MEDIUM')
base = t(lambda a,b: d.calc(small(a,.4),small(b,.4),None))
print("pose flow 0.4 fw", base)
for p, s, it, vr in [("MEDIUM",1,None,None),("MEDIUM",.6,None,None),("MEDIUM",.7,None,None),("MEDIUM",.75,None,None),
                     ("MEDIUM",1,None,0),("MEDIUM",1,12,1),("FAST",1,None,None),("ULTRAFAST",1,None,None),("ULTRAFAST",.75,None,None),("FAST",.75,None,None),("MEDIUM",.6,12,2)]:
    dd=dis(p,0,it,vr)
    m = t(lambda a,b: dd.calc(small(crop(a),s) if s!=1 else crop(a), small(crop(b),s) if s!=1 else crop(b),None))
    print(f"{p} scale {s} it {it} vr {vr}: {m:.2f} ms/dir ({m/base:.2f}x pose-flow dir)")
