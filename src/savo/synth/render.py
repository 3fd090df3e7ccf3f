"""Ray-casting renderer of a synthetic street: RGB and exact z-depth from a pinhole camera.

Every surface is a planar convex quad, so casting the rays of a frame is done quad by
quad over the quad's screen bounding box (a z-buffer): for pixel ray ``r = K^-1 (u, v, 1)``
the inverse depth of the quad's plane is linear in ``r``, and the inside test is the sign
of ``N_k . r`` for the planes ``N_k`` through the camera centre and each edge. Quads
crossing the near plane are clipped first; quads with small screen boxes are done in one
vectorised batch. The depth written is exactly the z of the ray-plane intersection at the
pixel centre, and the colour is evaluated at that same 3-D point (textures pre-filtered
over the pixel's footprint), with Lambertian shading from a fixed sun (it depends on the
surface normal only). Silhouettes and creases are then antialiased analytically from the
exact edge positions (:meth:`Renderer._antialias`); depth is never blended.

Pixels that hit nothing are sky: a colour by direction, depth 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from savo.synth import scene as S
from savo.synth.materials import SHADERS, Surface
from savo.synth.textures import TextureBank

NEAR = 0.05  # metres
_EDGE_EPS = 1e-9  # inside-test slack, so pixels on an edge shared by two quads are never lost
_SMALL_AREA = 256  # quads whose screen box has at most this many pixels are rasterised in one batch
FOOTPRINT_SCALE = 2.0  # texture pre-filter width, in pixels: soft enough for bilinear resampling


def _clip_near(poly: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a camera-frame polygon (k, 3) against z >= near."""
    out = []
    k = len(poly)
    for j in range(k):
        a, b = poly[j], poly[(j + 1) % k]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.asarray(out)


class Renderer:
    """Renders one scene at a fixed resolution and intrinsics.

    Args:
        scene: the street to render.
        K: (3, 3) pinhole intrinsics at ``height`` x ``width``.
        textures: the scene's noise tiles (made from ``scene.texture_seed`` when omitted).
        antialias: blend colours across geometric edges (off: one sample per pixel centre).
    """

    def __init__(self, scene: S.Scene, K: np.ndarray, height: int, width: int, textures: TextureBank | None = None,
                 antialias: bool = True):
        self.scene = scene
        self.antialias = antialias
        self.K = np.asarray(K, dtype=np.float64)
        self.height, self.width = int(height), int(width)
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        self.fx, self.fy, self.cx, self.cy = fx, fy, cx, cy
        self.rx = (np.arange(self.width) - cx) / fx  # ray x of each column (z = 1)
        self.ry = (np.arange(self.height) - cy) / fy
        self.textures = textures if textures is not None else TextureBank(scene.texture_seed)
        q = scene.quads
        self.centre = q.corners.mean(1)
        self.radius = np.linalg.norm(q.corners - self.centre[:, None], axis=2).max(1)
        # Frustum side planes (outward unit normals, camera frame), through the image borders.
        x0, x1 = (-0.5 - cx) / fx, (self.width - 0.5 - cx) / fx
        y0, y1 = (-0.5 - cy) / fy, (self.height - 0.5 - cy) / fy
        planes = np.array([[1.0, 0.0, -x1], [-1.0, 0.0, x0], [0.0, 1.0, -y1], [0.0, -1.0, y0]])
        self.frustum = planes / np.linalg.norm(planes, axis=1, keepdims=True)
        self.mean_f = 0.5 * (fx + fy)
        # Lambertian shading per quad: sky ambient (more for up-facing) + sun.
        st = scene.style
        up = -q.normal[:, 1]
        shade = st.ambient * (0.8 + 0.2 * up) + (1.0 - st.ambient) * np.clip(q.normal @ st.sun, 0.0, None)
        self.shade = (shade * st.exposure).astype(np.float32)
        self.material8 = q.material.astype(np.int8)  # int8 keys: numpy's stable sort is a radix sort
        self.obj = q.obj.astype(np.int32)
        self.face = q.face.astype(np.int8)
        self.street_mapping = q.mapping == S.MAP_STREET
        self.rx32 = self.rx.astype(np.float32)
        self.ry32 = self.ry.astype(np.float32)
        grid_x, grid_y = np.meshgrid(self.rx, self.ry)
        self.rx_flat = grid_x.ravel().astype(np.float32)
        self.ry_flat = grid_y.ravel().astype(np.float32)
        self.ray_len_flat = np.sqrt(grid_x**2 + grid_y**2 + 1.0).ravel().astype(np.float32)
        self.street32 = q.street.astype(np.float32)
        # Surfaces that continue smoothly across quads (road segments, facade pieces of one
        # building) share a group: no antialiasing between them.
        keys = np.stack([q.material, q.obj, q.face], 1)
        self.group = np.unique(keys, axis=0, return_inverse=True)[1].reshape(-1).astype(np.int64)

    # ---------------------------------------------------------------------------------
    def render(self, T_map_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Render the camera with camera-to-map pose ``T_map_cam`` (4, 4).

        Returns:
            ``rgb`` (H, W, 3) uint8 and ``depth`` (H, W) float32 z-depth in metres (0 = sky).
        """
        return self._shade(self._rasterize(np.asarray(T_map_cam, dtype=np.float64)))

    def rasterize(self, T_map_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Geometry only: ``depth`` (H, W) float32 metres (0 = sky) and ``quad`` (H, W) int32,
        the index into ``scene.quads`` seen at each pixel (-1 = sky)."""
        frame = self._rasterize(np.asarray(T_map_cam, dtype=np.float64))
        depth = np.zeros_like(frame.invz)
        hit = frame.ids >= 0
        depth[hit] = 1.0 / frame.invz[hit]
        return depth, frame.ids

    def _visible(self, R: np.ndarray, c: np.ndarray) -> np.ndarray:
        q = self.scene.quads
        rel = self.centre - c
        dist = np.linalg.norm(rel, axis=1)
        keep = dist - self.radius < q.far
        keep &= np.einsum("qi,qi->q", q.normal, c - q.corners[:, 0]) > 1e-9  # front-facing
        cam = rel @ R  # centres in the camera frame
        keep &= cam[:, 2] + self.radius > NEAR
        keep &= np.all(cam @ self.frustum.T < self.radius[:, None], axis=1)
        return np.flatnonzero(keep)

    def _rasterize(self, T: np.ndarray):
        R, c = T[:3, :3], T[:3, 3]
        H, W = self.height, self.width
        q = self.scene.quads
        idx = self._visible(R, c)
        n = len(idx)
        V = (q.corners[idx] - c) @ R  # (n, 4, 3) camera frame
        n_cam = q.normal[idx] @ R
        plane_d = np.einsum("ni,ni->n", n_cam, V[:, 0])  # n . p on the plane (< 0 when front-facing)
        coef = (n_cam / plane_d[:, None]).astype(np.float32)  # inverse depth = coef . (rx, ry, 1)
        fx, fy, cx, cy = self.fx, self.fy, self.cx, self.cy
        # Screen bounding boxes and edge planes (at most 5 edges: a quad clipped by the near
        # plane is a pentagon; unused rows are 0, which every pixel passes).
        boxes = np.zeros((n, 4), dtype=np.int64)
        edges = np.zeros((n, 5, 3), dtype=np.float32)
        front = np.all(V[:, :, 2] >= NEAR, axis=1)
        if front.any():
            P = V[front]
            pu = fx * P[:, :, 0] / P[:, :, 2] + cx
            pv = fy * P[:, :, 1] / P[:, :, 2] + cy
            boxes[front] = np.stack(
                [np.ceil(pu.min(1) - 1e-6), np.floor(pu.max(1) + 1e-6), np.ceil(pv.min(1) - 1e-6), np.floor(pv.max(1) + 1e-6)], 1
            ).astype(np.int64)
            edges[front, :4] = self._edge_planes(P)
        for j in np.flatnonzero(~front):
            poly = _clip_near(V[j], NEAR)
            if len(poly) < 3:
                boxes[j] = (1, 0, 1, 0)
                continue
            pu = fx * poly[:, 0] / poly[:, 2] + cx
            pv = fy * poly[:, 1] / poly[:, 2] + cy
            boxes[j] = (np.ceil(pu.min() - 1e-6), np.floor(pu.max() + 1e-6), np.ceil(pv.min() - 1e-6), np.floor(pv.max() + 1e-6))
            edges[j, : len(poly)] = self._edge_planes(poly[None])[0]
        boxes[:, 0] = np.maximum(boxes[:, 0], 0)
        boxes[:, 1] = np.minimum(boxes[:, 1], W - 1)
        boxes[:, 2] = np.maximum(boxes[:, 2], 0)
        boxes[:, 3] = np.minimum(boxes[:, 3], H - 1)
        bw = np.maximum(boxes[:, 1] - boxes[:, 0] + 1, 0)
        bh = np.maximum(boxes[:, 3] - boxes[:, 2] + 1, 0)
        area = bw * bh
        invz_buf = np.zeros((H, W), dtype=np.float32)
        id_buf = np.full((H, W), -1, dtype=np.int32)
        rx, ry = self.rx32, self.ry32
        eps = np.float32(-_EDGE_EPS)
        # Large quads one by one over their bounding box.
        for j in np.flatnonzero(area > _SMALL_AREA).tolist():
            u0, u1, v0, v1 = boxes[j].tolist()
            xs = rx[u0 : u1 + 1]
            ys = ry[v0 : v1 + 1, None]
            E = edges[j]
            inside = ((E[:, 0, None, None] * xs) + (E[:, 1, None, None] * ys + E[:, 2, None, None])).min(0)
            a, b, cc = coef[j].tolist()
            iz = (a * xs) + (b * ys + cc)
            zb = invz_buf[v0 : v1 + 1, u0 : u1 + 1]
            upd = (inside >= eps) & (iz > zb)
            np.copyto(zb, iz, where=upd)
            np.copyto(id_buf[v0 : v1 + 1, u0 : u1 + 1], idx[j], where=upd)
        # Small quads all at once: enumerate their boxes' pixels, keep the nearest inside
        # candidate of each pixel, and merge it into the buffers.
        small = np.flatnonzero((area > 0) & (area <= _SMALL_AREA))
        if len(small):
            counts = area[small]
            owner = np.repeat(small, counts)
            local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
            width = bw[owner]
            cu = boxes[owner, 0] + local % width
            cv = boxes[owner, 2] + local // width
            xs, ys = rx[cu], ry[cv]
            E = edges[owner]
            inside = np.min(E[:, :, 0] * xs[:, None] + E[:, :, 1] * ys[:, None] + E[:, :, 2], axis=1) >= eps
            C = coef[owner]
            iz = C[:, 0] * xs + C[:, 1] * ys + C[:, 2]
            flat = (cv * W + cu)[inside]
            iz, owner = iz[inside], owner[inside]
            order = np.lexsort((-iz, flat))  # per pixel, nearest first
            flat, iz, owner = flat[order], iz[order], owner[order]
            first = np.ones(len(flat), dtype=bool)
            first[1:] = flat[1:] != flat[:-1]
            flat, iz, owner = flat[first], iz[first], owner[first]
            nearer = iz > invz_buf.ravel()[flat]
            invz_buf.ravel()[flat[nearer]] = iz[nearer]
            id_buf.ravel()[flat[nearer]] = idx[owner[nearer]]
        local = np.full(len(q), -1, dtype=np.int64)
        local[idx] = np.arange(n)
        return _Frame(invz_buf, id_buf, R, c, local, edges, coef)

    @staticmethod
    def _edge_planes(P: np.ndarray) -> np.ndarray:
        """(n, k, 3) convex polygons in the camera frame -> (n, k, 3) unit normals of the
        planes through the camera centre and each edge, oriented so the inside is >= 0."""
        N = np.cross(P, np.roll(P, -1, axis=1))
        N /= np.maximum(np.linalg.norm(N, axis=2, keepdims=True), 1e-300)
        g = P.mean(1)
        N *= np.where(np.einsum("nki,ni->nk", N, g) >= 0, 1.0, -1.0)[:, :, None]
        return N.astype(np.float32)

    # ---------------------------------------------------------------------------------
    def _shade(self, frame: "_Frame"):
        H, W = self.height, self.width
        sc = self.scene
        q = sc.quads
        R, c = frame.R, frame.c
        flat_ids = frame.ids.ravel()
        pix = np.flatnonzero(flat_ids >= 0)
        # Process the pixels sorted by material, so that each material is one slice.
        mat = self.material8[flat_ids[pix]]
        order = np.argsort(mat, kind="stable")
        pix = pix[order]
        mat = mat[order]
        qid = flat_ids[pix]
        z = np.float32(1.0) / frame.invz.ravel()[pix]
        rx = self.rx_flat[pix]
        ry = self.ry_flat[pix]
        # Surface coordinates are affine in the camera ray times depth: per quad,
        # u = z (A . r) + B with A = R^T e1 and B = e1 . (c - origin) + shift.
        Ae1 = q.e1 @ R
        Ae2 = q.e2 @ R
        Be1 = np.einsum("qi,qi->q", q.e1, c - q.origin) + q.uv_shift[:, 0]
        Be2 = np.einsum("qi,qi->q", q.e2, c - q.origin) + q.uv_shift[:, 1]
        plane_dist = np.abs(np.einsum("qi,qi->q", q.normal, c - q.corners[:, 0]))
        table = np.concatenate([Ae1.T, Be1[None], Ae2.T, Be2[None], plane_dist[None]], 0).astype(np.float32)
        g = table[:, qid]  # (9, N): one contiguous row per coefficient
        u = z * (g[0] * rx + g[1] * ry + g[2]) + g[3]
        v = z * (g[4] * rx + g[5] * ry + g[6]) + g[7]
        # Footprint of a pixel on the surface: distance / focal, stretched at grazing
        # incidence (cos = plane distance / hit distance), at most 4x.
        dist = z * self.ray_len_flat[pix]
        cos = np.clip(g[8] / dist, 0.25, 1.0)
        fw = dist * np.float32(FOOTPRINT_SCALE / self.mean_f) / cos
        street = self.street_mapping[qid]
        if street.any():
            # Horizontal ribbon quads: (u, v) = (s, d), the exact inverse of the mitred ribbon map.
            Si, Li, k0, k1 = self.street32[qid[street]].T
            d = v[street]
            u[street] = Si + Li * (u[street] - d * k0) / (Li + d * (k1 - k0))
        colour = np.zeros((len(pix), 4), dtype=np.float32)  # RGB + padding: 16-byte rows scatter fast
        bounds = np.searchsorted(mat, np.arange(len(S.MATERIAL_NAMES) + 1))
        obj, face, shade = self.obj[qid], self.face[qid], self.shade[qid]
        for m in range(len(S.MATERIAL_NAMES)):
            a, b = bounds[m], bounds[m + 1]
            if a == b:
                continue
            surf = Surface(u=u[a:b], v=v[a:b], fw=fw[a:b], obj=obj[a:b], face=face[a:b])
            colour[a:b, :3] = SHADERS[m](surf, sc, self.textures) * shade[a:b, None]
        image = np.zeros((H * W, 4), dtype=np.float32)
        image.view(np.complex128)[pix, 0] = colour.view(np.complex128)[:, 0]
        sky = np.flatnonzero(flat_ids < 0)
        image[sky, :3] = self._sky(R, sky)
        if self.antialias:
            self._antialias(image, frame)
        rgb = (np.clip(image[:, :3], 0.0, 1.0) * np.float32(255.0) + np.float32(0.5)).astype(np.uint8).reshape(H, W, 3)
        depth = np.zeros(H * W, dtype=np.float32)
        depth[pix] = z
        return rgb, depth.reshape(H, W)

    def _antialias(self, image: np.ndarray, frame: "_Frame") -> None:
        """Blend colours across silhouettes and creases by the exact edge positions (in place).

        For every pair of neighbouring pixels that see different surfaces, the boundary
        between them is an edge of the nearer surface's quad; where it crosses the segment
        between the two pixel centres is known exactly from the edge planes. Each pixel then
        takes from its neighbour the fraction of its footprint (a 1-D box, weighted by how
        much the edge faces this direction) that lies beyond the boundary. Depth stays the
        exact depth at the pixel centre.
        """
        H, W = self.height, self.width
        ids = frame.ids.ravel()
        group = np.where(ids >= 0, self.group[np.maximum(ids, 0)], -1)
        step_h = np.array([1.0 / self.fx, 0.0, 0.0], dtype=np.float32)
        step_v = np.array([0.0, 1.0 / self.fy, 0.0], dtype=np.float32)
        delta = np.zeros_like(image)
        g2 = group.reshape(H, W)
        for axis, step, cut in ((0, step_h, g2[:, :-1] != g2[:, 1:]), (1, step_v, g2[:-1, :] != g2[1:, :])):
            rows, cols = np.nonzero(cut)
            a = rows * W + cols
            b = a + (1 if axis == 0 else W)
            la, lb = frame.local[np.maximum(ids[a], 0)], frame.local[np.maximum(ids[b], 0)]
            sky_a, sky_b = ids[a] < 0, ids[b] < 0
            r0 = np.stack([self.rx_flat[a], self.ry_flat[a], np.ones(len(a), dtype=np.float32)], 1)
            r1 = r0 + step
            # Where a's quad ends and b's quad starts along the segment (x = 0 at a, 1 at b).
            Ea, Eb = frame.edges[la], frame.edges[lb]
            ea0, ea1 = np.einsum("nki,ni->nk", Ea, r0), np.einsum("nki,ni->nk", Ea, r1)
            eb0, eb1 = np.einsum("nki,ni->nk", Eb, r0), np.einsum("nki,ni->nk", Eb, r1)
            with np.errstate(divide="ignore", invalid="ignore"):
                xa = np.where(ea1 < ea0, ea0 / (ea0 - ea1), np.inf)
                xb = np.where(eb1 > eb0, eb0 / (eb0 - eb1), -np.inf)
            ka, kb = np.argmin(xa, 1), np.argmax(xb, 1)
            end_a = np.clip(np.take_along_axis(xa, ka[:, None], 1)[:, 0], 0.0, 1.0)
            start_b = np.clip(np.take_along_axis(xb, kb[:, None], 1)[:, 0], 0.0, 1.0)
            # The nearer surface (larger inverse depth mid-way) owns the boundary.
            mid = r0 + 0.5 * step
            iz_a = np.where(sky_a, -np.inf, np.einsum("ni,ni->n", frame.coef[la], mid))
            iz_b = np.where(sky_b, -np.inf, np.einsum("ni,ni->n", frame.coef[lb], mid))
            a_front = iz_a >= iz_b
            bound = np.where(a_front, end_a, start_b)
            normal = np.where(a_front[:, None], Ea[np.arange(len(a)), ka], Eb[np.arange(len(a)), kb])
            gx, gy = np.abs(normal[:, 0]) / self.fx, np.abs(normal[:, 1]) / self.fy
            weight = ((gx if axis == 0 else gy) / np.maximum(gx + gy, 1e-12)).astype(np.float32)
            wa = (np.clip(0.5 - bound, 0.0, 0.5) * weight)[:, None]
            wb = (np.clip(bound - 0.5, 0.0, 0.5) * weight)[:, None]
            diff = image[b] - image[a]
            delta[a] += wa * diff
            delta[b] -= wb * diff
        image += delta

    def _sky(self, R: np.ndarray, pix: np.ndarray) -> np.ndarray:
        """(N, 3) float32 sky colour of flat pixel indices ``pix``, by the elevation of the ray."""
        st = self.scene.style
        rx, ry = self.rx_flat[pix], self.ry_flat[pix]
        up = -(np.float32(R[1, 0]) * rx + np.float32(R[1, 1]) * ry + np.float32(R[1, 2]))
        t = np.sqrt(np.clip(up / self.ray_len_flat[pix] * np.float32(1.0 / 0.6), 0.0, 1.0))
        return st.sky_horizon + (st.sky_zenith - st.sky_horizon) * t[:, None]


@dataclass
class _Frame:
    """What rasterising one view produced."""

    invz: np.ndarray  # (H, W) float32 inverse depth, 0 = sky
    ids: np.ndarray  # (H, W) int32 quad index, -1 = sky
    R: np.ndarray  # (3, 3) camera-to-map rotation
    c: np.ndarray  # (3,) camera centre, map frame
    local: np.ndarray  # (Q,) row of each visible quad in ``edges`` / ``coef``, -1 if not visible
    edges: np.ndarray  # (n, 5, 3) float32 edge planes of the visible quads (inside >= 0)
    coef: np.ndarray  # (n, 3) float32 inverse-depth plane of the visible quads
