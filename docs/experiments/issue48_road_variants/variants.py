import sys, time
import numpy as np, cv2
sys.path.insert(0, "/tmp/i48")
from replay import replay, show
from savo.infer.engine.geometric_pose import GeometricPose, GeometricPoseSettings, TwoViewObservation
from savo.infer.engine.road_scale import RoadScale, dis_flow
from savo.geometry.two_view import (backproject_points, fit_road_plane, flow_correspondences, triangulate_depth,
    rotation_between_rays, derotated_parallax, essential_pose)
from savo.geometry import resize_intrinsics

class Var(GeometricPose):
    """observe() with a pluggable road function road(self, ctx) -> metres or None."""
    road_fn = None
    road_every = 1
    def reset(self):
        super().reset()
        self._prev_native = None
        self._n = 0
    def observe(self, grey_native):
        t0 = time.perf_counter()
        grey = self.shrink(grey_native)
        prev, self._prev = self._prev, grey
        gradient = self._gradient(grey)
        prev_gradient, self._prev_gradient = self._prev_gradient, gradient
        prev_native, self._prev_native = self._prev_native, grey_native
        if prev is None:
            return None
        self._n += 1
        st = self.settings
        forward = self._forward.calc(prev, grey, None)
        backward = self._backward.calc(grey, prev, None)
        p_prev, p_new = flow_correspondences(forward, backward, step=st.grid_step, max_fb_error=st.max_fb_error_px)
        p_prev, p_new = self._textured(prev_gradient, gradient, p_prev, p_new)
        median = float(np.median(np.linalg.norm(p_new - p_prev, axis=1))) if len(p_prev) else 0.0
        pose = rotation = None
        if len(p_prev) >= st.min_points and median >= st.stationary_px:
            rotation = rotation_between_rays(p_prev, p_new, self.K)
            if np.median(derotated_parallax(p_prev, p_new, self.K, rotation)) >= st.rotation_only_px:
                rotation = None
                pose = essential_pose(p_prev, p_new, self.K, threshold_px=st.threshold_px)
        road_step = relative = tri = None
        if pose is not None:
            tri = triangulate_depth(p_prev[pose.inliers], p_new[pose.inliers], self.K, pose.T_prev_new)
            if self.road is not None and self._n % self.road_every == 0:
                ctx = dict(prev_native=prev_native, new_native=grey_native, prev=prev, new=grey, forward=forward,
                           backward=backward, pose=pose, p_prev=p_prev, p_new=p_new, tri=tri)
                road_step = type(self).road_fn(self, ctx)
            if self._prev_pair is not None:
                relative = self._relative_length(p_prev[pose.inliers], tri)
        self._prev_backward, self._prev_pair = backward, None if pose is None else pose.T_prev_new
        ms = 1000.0 * (time.perf_counter() - t0)
        return TwoViewObservation(p_prev, p_new, median, pose, ms, road_step, relative, rotation, tri)

def fit_height(self, p_prev, p_new, K, T):
    tri = triangulate_depth(p_prev, p_new, K, T)
    z = tri.depth_new
    good = np.isfinite(z) & (tri.parallax_deg >= self.settings.min_parallax_deg)
    fit = fit_road_plane(backproject_points(p_new[good], z[good], K))
    return None if fit is None else self.camera_height / fit[0]

def road_native(self, ctx):  # today's
    rs = self.road
    top, bottom, left, right = rs.road_window
    a = np.ascontiguousarray(ctx["prev_native"][top:bottom, left:right]); b = np.ascontiguousarray(ctx["new_native"][top:bottom, left:right])
    return rs.step_metres(a, b, ctx["pose"].T_prev_new)

def make_scaled(scale, finest=0, preset="medium", step=None, fb=None, it=None, vr=None, forward_only=False, stride=None, epi=None, half_width=None, below=None):
    """The road crop resized to `scale` of native, DIS with finest scale `finest`."""
    def fn(self, ctx):
        rs = self.road
        if not hasattr(self, "_rd"):
            self._rd = [dis_flow(preset, finest_scale=finest) for _ in range(2)]
            for d in self._rd:
                if it is not None: d.setGradientDescentIterations(it)
                if vr is not None: d.setVariationalRefinementIterations(vr)
                if stride is not None: d.setPatchStride(stride)
        top, bottom, left, right = rs.road_window
        if half_width is not None or below is not None:
            h0, w0 = ctx["new_native"].shape
            cx, cy = self.K_native[0, 2], self.K_native[1, 2]
            if below is not None: top = int(round(cy + below * h0))
            if half_width is not None: left, right = int(round(cx - half_width * w0)), int(round(cx + half_width * w0))
        def crop(g):
            c = g[top:bottom, left:right]
            if scale != 1:
                c = cv2.resize(c, (round(c.shape[1] * scale), round(c.shape[0] * scale)), interpolation=cv2.INTER_AREA)
            return np.ascontiguousarray(c)
        a, b = crop(ctx["prev_native"]), crop(ctx["new_native"])
        sx, sy = a.shape[1] / (right - left), a.shape[0] / (bottom - top)
        def to_native(p):
            q = (p + 0.5) / np.array([sx, sy]) - 0.5
            return q + np.array([left, top], np.float64)
        f = self._rd[0].calc(a, b, None)
        gs = step or max(1, round(self.settings.road_grid_step * scale))
        if forward_only:
            ys, xs = np.mgrid[gs // 2:f.shape[0]:gs, gs // 2:f.shape[1]:gs]
            pp = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float64)
            pn = pp + f[ys.ravel(), xs.ravel()].astype(np.float64)
            ok = (pn[:, 0] >= 0) & (pn[:, 0] <= f.shape[1] - 1) & (pn[:, 1] >= 0) & (pn[:, 1] <= f.shape[0] - 1)
            pp, pn = pp[ok], pn[ok]
            if epi is not None:
                q0, q1 = to_native(pp), to_native(pn)
                T = ctx["pose"].T_prev_new  # x_prev = R x_new + t
                R, t = T[:3, :3], T[:3, 3]
                tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
                Kn = self.K_native; Ki = np.linalg.inv(Kn)
                F = Ki.T @ tx @ R @ Ki  # x_prev^T F x_new = 0
                h0_ = np.c_[q0, np.ones(len(q0))]; h1_ = np.c_[q1, np.ones(len(q1))]
                l = h1_ @ F.T  # lines in prev image
                dist = np.abs(np.sum(l * h0_, 1)) / np.hypot(l[:, 0], l[:, 1])
                keep = dist < epi
                pp, pn = pp[keep], pn[keep]
        else:
            bw = self._rd[1].calc(b, a, None)
            pp, pn = flow_correspondences(f, bw, step=gs, max_fb_error=fb or self.settings.max_fb_error_px)
        return fit_height(self, to_native(pp), to_native(pn), self.K_native, ctx["pose"].T_prev_new)
    return fn

def road_pose_flow(self, ctx, correction=1.0):
    """The road from the pose flow's consistent correspondences inside the road window."""
    rs = self.road
    top, bottom, left, right = rs.road_window
    h0, w0 = self._prev_native.shape
    h, w = self.geometry_hw
    sx, sy = w / w0, h / h0
    p_prev, p_new = ctx["p_prev"], ctx["p_new"]
    u, v = (p_new[:, 0] + 0.5) / sx - 0.5, (p_new[:, 1] + 0.5) / sy - 0.5
    m = (v >= top) & (u >= left) & (u < right)
    r = fit_height(self, p_prev[m], p_new[m], self.K, ctx["pose"].T_prev_new)
    return None if r is None else r * correction

def road_pose_flow_all(self, ctx, correction=1.0):
    """Same with an untextured-too grid (flow_correspondences of the pose flow, no texture test)."""
    rs = self.road
    top, bottom, left, right = rs.road_window
    h0, w0 = self._prev_native.shape
    h, w = self.geometry_hw
    sx, sy = w / w0, h / h0
    p_prev, p_new = flow_correspondences(ctx["forward"], ctx["backward"], step=2, max_fb_error=self.settings.max_fb_error_px)
    u, v = (p_new[:, 0] + 0.5) / sx - 0.5, (p_new[:, 1] + 0.5) / sy - 0.5
    m = (v >= top) & (u >= left) & (u < right)
    r = fit_height(self, p_prev[m], p_new[m], self.K, ctx["pose"].T_prev_new)
    return None if r is None else r * correction

def variant(fn, every=1):
    return type("V", (Var,), {"road_fn": fn, "road_every": every})

if __name__ == "__main__":
    which = sys.argv[1:]
    V = {
        "native (today)": variant(road_native),
        "pose flow": variant(road_pose_flow),
        "pose flow grid2 no texture": variant(road_pose_flow_all),
        "crop 0.4 fs0": variant(make_scaled(0.4)),
        "crop 0.5 fs0": variant(make_scaled(0.5)),
        "crop 0.5 fs0 fwd-only": variant(make_scaled(0.5, forward_only=True)),
        "crop 0.6 fs0": variant(make_scaled(0.6)),
        "crop 1 fs1": variant(make_scaled(1.0, finest=1)),
        "ultrafast crop 1 fs0": variant(make_scaled(1.0, preset="ultrafast")),
        "ultrafast crop 0.75 fs0": variant(make_scaled(0.75, preset="ultrafast")),
        "fast crop 1 fs0": variant(make_scaled(1.0, preset="fast")),
        "fast crop 0.75 fs0": variant(make_scaled(0.75, preset="fast")),
        "medium crop 1 fs0 vr0": variant(make_scaled(1.0, vr=0)),
        "medium crop 1 fs0 it12 vr1": variant(make_scaled(1.0, it=12, vr=1)),
        "crop 0.7 fs0": variant(make_scaled(0.7)),
        "crop 0.75 fs0": variant(make_scaled(0.75)),
        "crop 0.6 fs0 it12 vr2": variant(make_scaled(0.6, it=12, vr=2)),
        "ultrafast crop 1 fs0 fwd-only": variant(make_scaled(1.0, preset="ultrafast", forward_only=True)),
        "medium crop 1 fs0 fwd-only": variant(make_scaled(1.0, forward_only=True)),
        "native vr0 fwd": variant(make_scaled(1.0, vr=0, forward_only=True)),
        "native vr0 fwd epi1": variant(make_scaled(1.0, vr=0, forward_only=True, epi=1.0)),
        "native fwd epi1": variant(make_scaled(1.0, forward_only=True, epi=1.0)),
        "native vr0 it12 fwd": variant(make_scaled(1.0, vr=0, it=12, forward_only=True)),
        "native vr0 s4 fwd": variant(make_scaled(1.0, vr=0, stride=4, forward_only=True)),
        "native vr1 s4 it12 fwd": variant(make_scaled(1.0, vr=1, it=12, stride=4, forward_only=True)),
        "c0.75 vr0": variant(make_scaled(0.75, vr=0)),
        "c0.75 fwd epi1": variant(make_scaled(0.75, forward_only=True, epi=1.0)),
        "native hw0.15 fwd": variant(make_scaled(1.0, forward_only=True, half_width=0.15)),
        "native hw0.15": variant(make_scaled(1.0, half_width=0.15)),
        "native hw0.15 vr0": variant(make_scaled(1.0, half_width=0.15, vr=0)),
        "c0.75 vr0 fwd epi1": variant(make_scaled(0.75, vr=0, forward_only=True, epi=1.0)),
        "c0.6 fwd epi1": variant(make_scaled(0.6, forward_only=True, epi=1.0)),
        "c0.6 vr0 fwd epi1": variant(make_scaled(0.6, vr=0, forward_only=True, epi=1.0)),
        "c0.5 fwd epi1": variant(make_scaled(0.5, forward_only=True, epi=1.0)),
        "c0.75 fwd epi0.5": variant(make_scaled(0.75, forward_only=True, epi=0.5)),
        "c0.75 it12 fwd epi1": variant(make_scaled(0.75, it=12, forward_only=True, epi=1.0)),
        "uf native fwd epi1": variant(make_scaled(1.0, preset="ultrafast", forward_only=True, epi=1.0)),
        "fast native fwd epi1": variant(make_scaled(1.0, preset="fast", forward_only=True, epi=1.0)),
        "native vr0 fwd epi0.5": variant(make_scaled(1.0, vr=0, forward_only=True, epi=0.5)),
        "crop 1 fs0 every2": variant(road_native, 2),
        "crop 1 fs0 every4": variant(road_native, 4),
        "crop 1 fs0 every8": variant(road_native, 8),
    }
    for name, cls in V.items():
        if not which or any(w in name for w in which):
            show(name, make=cls)
