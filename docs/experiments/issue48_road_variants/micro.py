import time, numpy as np, cv2
cv2.setNumThreads(1)
c = np.load("/tmp/i48/cache_07.npz")
G = c["greys"][:40]
def t(fn, n=39):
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
d=dis('MEDIUM')
print("pose flow 0.4 fw only", t(lambda a,b: d.calc(small(a,.4),small(b,.4),None)))
crop = lambda g: np.ascontiguousarray(g[229:370, 306:919])
d0=dis('MEDIUM',0)
print("road native fs0 fw", t(lambda a,b: d0.calc(crop(a),crop(b),None)))
d1=dis('MEDIUM',1)
print("road native fs1 fw", t(lambda a,b: d1.calc(crop(a),crop(b),None)))
print("road half fs0 fw", t(lambda a,b: d0.calc(small(crop(a),.5),small(crop(b),.5),None)))
print("road 0.4 fs0 fw", t(lambda a,b: d0.calc(small(crop(a),.4),small(crop(b),.4),None)))
dv=dis('MEDIUM',0,vr=0)
print("road native fs0 novr fw", t(lambda a,b: dv.calc(crop(a),crop(b),None)))
