"""Procedural street scenes: a street laid out along a smooth centreline, made of planar quads.

Map frame (internal to the generator): x and z horizontal, y down (gravity), the road
surface is the plane y = 0, so a point h metres above the road has y = -h. The street is
described in a curvilinear frame ``(s, d)``: ``s`` is the distance along the centreline,
``d`` the signed lateral offset (positive to the right when looking along +s).

Two descriptions of the centreline are used:

- :class:`Centreline`, a smooth curve (curvature ramps, constant-radius arcs, straights)
  sampled every 0.5 m; the car drives along it.
- :class:`Ribbon`, an inscribed polyline through some of those samples (a vertex every
  6 degrees of heading or 30 m). Every surface of the street is a planar convex quad
  built from the ribbon, so the geometry (and hence the depth ground truth) is exact.
  Offsetting a polyline uses mitre vectors at the vertices, so the offset surfaces of
  consecutive segments join without gaps, and the map ``(s, d) -> (x, z)`` is continuous.

Everything is generated from a :class:`numpy.random.Generator`; the same generator state
gives the same scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Materials (indices into the shading functions of savo.synth.materials).
ROAD, SIDEWALK, KERB, FACADE, SIDEWALL, CAR_BODY, CAR_CABIN, POLE, TRUNK, CANOPY = range(10)
MATERIAL_NAMES = ("road", "sidewalk", "kerb", "facade", "sidewall", "car_body", "car_cabin", "pole", "trunk", "canopy")

# How a quad maps a hit point to surface coordinates (u, v) in metres.
MAP_PLANAR = 0  # u = (P - origin).e1 + u_shift, v = (P - origin).e2 + v_shift
MAP_STREET = 1  # horizontal ribbon quad: (u, v) = (s, d), exact inverse of the mitred ribbon map

# Box faces (quads of cars, poles, trees): which side of the box.
FACE_RIGHT, FACE_LEFT, FACE_FRONT, FACE_BACK, FACE_TOP = range(5)

CENTRELINE_STEP = 0.5  # metres between centreline samples
RIBBON_MAX_TURN = np.deg2rad(6.0)  # heading change that starts a new ribbon vertex
RIBBON_MAX_LENGTH = 30.0  # longest ribbon segment, metres
MIN_TURN_RADIUS = 25.0  # keeps every street surface (|d| < 12 m) well inside the curvature radius
MAX_HEADING = np.deg2rad(75.0)  # the street never turns back on itself

# Per-quad cull distances (metres from the camera): far-away small objects are skipped.
FAR_STREET = 230.0
FAR_CAR = 130.0
FAR_PROP = 110.0


# --------------------------------------------------------------------------------------
# Street style: per-sequence parameters
# --------------------------------------------------------------------------------------


@dataclass
class StreetStyle:
    """Per-sequence look of the street; every field is drawn by :func:`sample_style`."""

    road_half_width: float
    sidewalk_width: float
    kerb_height: float
    max_setback: float
    asphalt: np.ndarray  # (3,) albedo
    paint: np.ndarray  # (3,) lane-marking albedo
    sidewalk: np.ndarray  # (3,)
    kerb: np.ndarray  # (3,)
    paving: float  # paving tile size, metres
    centre_line: int  # 0 none, 1 dashed, 2 solid
    edge_lines: bool
    lane_dividers: bool  # dashed lines at +-half_width/2 on wide roads
    dash_period: float
    dash_length: float
    building_height: tuple[float, float]
    building_hue: float  # centre of the facade palette, [0, 1)
    building_saturation: float
    car_density: float  # probability that a parking slot holds a car
    prop_spacing: tuple[float, float]  # distance between poles/trees
    tree_fraction: float
    sun: np.ndarray  # (3,) unit vector towards the sun, map frame
    ambient: float
    sky_horizon: np.ndarray  # (3,)
    sky_zenith: np.ndarray  # (3,)
    exposure: float
    lane_offset: float  # where the car drives, d of the lane centre

    def __post_init__(self) -> None:
        # Colours in the shader's working precision.
        for name in ("asphalt", "paint", "sidewalk", "kerb", "sky_horizon", "sky_zenith"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.float32))


def _hsv(h: float, s: float, v: float) -> np.ndarray:
    """HSV in [0, 1] to an RGB albedo (3,)."""
    h = (h % 1.0) * 6.0
    i = int(h)
    f = h - i
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    return np.array([(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i % 6])


def sample_style(rng: np.random.Generator) -> StreetStyle:
    hw = float(rng.uniform(4.0, 6.5))
    grey = rng.uniform(0.26, 0.40)
    sun_elev = rng.uniform(np.deg2rad(25), np.deg2rad(65))
    sun_az = rng.uniform(0, 2 * np.pi)
    sun = np.array([np.cos(sun_elev) * np.sin(sun_az), -np.sin(sun_elev), np.cos(sun_elev) * np.cos(sun_az)])
    sw_tone = rng.uniform(0.45, 0.65)
    sw_tint = rng.choice([0, 1, 2])  # grey, warm (reddish pavers), cool
    sw = np.array([sw_tone, sw_tone, sw_tone]) * (
        np.array([1.0, 1.0, 1.0]), np.array([1.12, 0.92, 0.82]), np.array([0.95, 0.98, 1.05])
    )[sw_tint]
    heights_lo = rng.uniform(5.0, 10.0)
    return StreetStyle(
        road_half_width=hw,
        sidewalk_width=float(rng.uniform(1.8, 3.5)),
        kerb_height=float(rng.uniform(0.11, 0.16)),
        max_setback=2.0,
        asphalt=grey * np.array([1.0, 1.0, 1.02]) * rng.uniform(0.97, 1.03, 3),
        paint=np.array([0.88, 0.88, 0.86]) if rng.random() < 0.85 else np.array([0.92, 0.80, 0.35]),
        sidewalk=sw,
        kerb=np.full(3, rng.uniform(0.55, 0.72)),
        paving=float(rng.choice([0.3, 0.4, 0.5, 0.6])),
        centre_line=int(rng.choice([0, 1, 1, 1, 2])),
        edge_lines=bool(rng.random() < 0.6),
        lane_dividers=bool(hw > 5.0 and rng.random() < 0.7),
        dash_period=float(rng.uniform(6.0, 12.0)),
        dash_length=float(rng.uniform(2.0, 4.0)),
        building_height=(heights_lo, heights_lo + rng.uniform(6.0, 16.0)),
        building_hue=float(rng.random()),
        building_saturation=float(rng.uniform(0.1, 0.45)),
        car_density=float(rng.uniform(0.35, 0.9)),
        prop_spacing=(float(rng.uniform(8.0, 15.0)), float(rng.uniform(18.0, 40.0))),
        tree_fraction=float(rng.uniform(0.0, 1.0)),
        sun=sun,
        ambient=float(rng.uniform(0.45, 0.6)),
        sky_horizon=np.array([0.80, 0.85, 0.90]) * rng.uniform(0.95, 1.05),
        sky_zenith=np.array([0.38, 0.55, 0.85]) * rng.uniform(0.85, 1.1),
        exposure=float(rng.uniform(0.9, 1.1)),
        # Right of the centre line, at least 1.3 m (ego half-width + margin) from the parked cars,
        # whose inner side is about 2.2 m inside the kerb.
        lane_offset=float(np.clip(0.5 * (hw - 2.2), 0.0, hw - 3.5)),
    )


# --------------------------------------------------------------------------------------
# Centreline and ribbon
# --------------------------------------------------------------------------------------


@dataclass
class Centreline:
    """Smooth street centreline sampled every :data:`CENTRELINE_STEP` metres.

    ``heading`` is the direction of travel: the unit tangent is ``(sin h, cos h)`` in
    map (x, z); the right-hand normal is ``(cos h, -sin h)``. Positive curvature turns right.
    """

    s: np.ndarray  # (M,) arclength, metres (starts negative: the street begins behind the car)
    xz: np.ndarray  # (M, 2)
    heading: np.ndarray  # (M,)
    curvature: np.ndarray  # (M,)

    def sample(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Linear interpolation at arclengths ``s`` (N,) -> xz (N, 2), heading (N,), curvature (N,)."""
        s = np.asarray(s, dtype=np.float64)
        x = np.interp(s, self.s, self.xz[:, 0])
        z = np.interp(s, self.s, self.xz[:, 1])
        return np.stack([x, z], -1), np.interp(s, self.s, self.heading), np.interp(s, self.s, self.curvature)


def make_centreline(rng: np.random.Generator, length: float, behind: float = 40.0) -> Centreline:
    """Straights joined by turns of 20-90 degrees (radius 25-60 m, clothoid-like curvature ramps).

    The first turn starts 20-70 m after s = 0, so every sequence longer than ~150 frames
    contains a turn. Turn directions are chosen so that the heading stays within 75
    degrees of the initial one: the street never crosses itself.
    """
    s = np.arange(-behind, length + CENTRELINE_STEP, CENTRELINE_STEP)
    kappa = np.zeros_like(s)
    heading_now = 0.0
    pos = float(rng.uniform(20.0, 70.0))
    while pos < length:
        angle = float(rng.uniform(np.deg2rad(20), np.deg2rad(90)))
        sign = 1.0 if rng.random() < 0.5 else -1.0
        if abs(heading_now + sign * angle) > MAX_HEADING:
            sign = -sign
        angle = min(angle, MAX_HEADING - sign * heading_now)  # room left in that direction
        radius = float(rng.uniform(MIN_TURN_RADIUS, 60.0))
        gap = float(rng.uniform(30.0, 150.0))
        if angle > np.deg2rad(5):
            arc = radius * angle
            ramp = min(0.35 * arc, 12.0)
            const = arc - ramp  # heading change = k * (const + ramp)
            k = sign / radius
            a, b, c, e = pos, pos + ramp, pos + ramp + const, pos + 2 * ramp + const
            up = (s >= a) & (s < b)
            kappa[up] = k * (s[up] - a) / ramp
            kappa[(s >= b) & (s < c)] = k
            down = (s >= c) & (s < e)
            kappa[down] = k * (e - s[down]) / ramp
            heading_now += sign * angle
            pos = e + gap
        else:
            pos += gap
    # Trapezoidal integration: heading from curvature, position from heading.
    heading = np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * CENTRELINE_STEP)])
    heading -= np.interp(0.0, s, heading)
    mid = 0.5 * (heading[1:] + heading[:-1])
    steps = np.stack([np.sin(mid), np.cos(mid)], -1) * CENTRELINE_STEP
    xz = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, 0)])
    origin = np.array([np.interp(0.0, s, xz[:, 0]), np.interp(0.0, s, xz[:, 1])])
    return Centreline(s=s, xz=xz - origin, heading=heading, curvature=kappa)


class Ribbon:
    """An inscribed polyline of the centreline with mitred offsets.

    The point at ``(s, d)`` in segment ``i`` (``S[i] <= s <= S[i+1]``, ``f`` the fraction
    along it) is ``V[i] + f (V[i+1] - V[i]) + d (M[i] + f (M[i+1] - M[i]))`` where the
    mitre vectors ``M`` satisfy ``M[i] . n[i-1] = M[i] . n[i] = 1``; its inverse is
    ``d = (P - V[i]) . n[i]``, ``f = ((P - V[i]) . dir[i] - d k0[i]) / (L[i] + d (k1[i] - k0[i]))``.
    """

    def __init__(self, centreline: Centreline):
        h = centreline.heading
        keep = [0]
        for j in range(1, len(h) - 1):
            if abs(h[j] - h[keep[-1]]) >= RIBBON_MAX_TURN or centreline.s[j] - centreline.s[keep[-1]] >= RIBBON_MAX_LENGTH:
                keep.append(j)
        keep.append(len(h) - 1)
        V = centreline.xz[keep]
        seg = V[1:] - V[:-1]
        L = np.linalg.norm(seg, axis=1)
        dirs = seg / L[:, None]
        nrm = np.stack([dirs[:, 1], -dirs[:, 0]], -1)
        M = np.empty_like(V)
        M[0], M[-1] = nrm[0], nrm[-1]
        m = nrm[:-1] + nrm[1:]
        M[1:-1] = m / np.sum(m * nrm[1:], axis=1, keepdims=True)
        self.V, self.seg, self.L, self.dir, self.nrm, self.M = V, seg, L, dirs, nrm, M
        self.k0 = np.sum(M[:-1] * dirs, axis=1)
        self.k1 = np.sum(M[1:] * dirs, axis=1)
        self.S = centreline.s[keep[0]] + np.concatenate([[0.0], np.cumsum(L)])
        self._cum_len = np.concatenate([[0.0], np.cumsum(L)])
        self._cum_stretch = np.concatenate([[0.0], np.cumsum(self.k1 - self.k0)])

    @property
    def num_segments(self) -> int:
        return len(self.L)

    def locate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Segment index (N,) and fraction along it (N,) of arclengths ``s``."""
        s = np.asarray(s, dtype=np.float64)
        i = np.clip(np.searchsorted(self.S, s, side="right") - 1, 0, self.num_segments - 1)
        return i, (s - self.S[i]) / self.L[i]

    def point(self, s: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Map (x, z) (N, 2) of street coordinates ``(s, d)``."""
        i, f = self.locate(s)
        f = f[..., None]
        d = np.asarray(d, dtype=np.float64)[..., None]
        return self.V[i] + f * self.seg[i] + d * (self.M[i] + f * (self.M[i + 1] - self.M[i]))

    def offset_direction(self, s: np.ndarray) -> np.ndarray:
        """(N, 2) direction of the line of constant ``s`` (not unit; its dot with n[i] is 1)."""
        i, f = self.locate(s)
        return self.M[i] + f[..., None] * (self.M[i + 1] - self.M[i])

    def breakpoints(self, s0: float, s1: float) -> np.ndarray:
        """``s0``, the ribbon vertices strictly between, ``s1``: the pieces of [s0, s1] that are flat."""
        inner = self.S[(self.S > s0 + 1e-6) & (self.S < s1 - 1e-6)]
        return np.concatenate([[s0], inner, [s1]])

    def offset_length(self, i: int, d: float) -> float:
        """Length along the offset polyline at ``d`` from vertex 0 to vertex ``i``."""
        return float(self._cum_len[i] + d * self._cum_stretch[i])

    def offset_arclength(self, s: float, d: float) -> float:
        """Length along the offset polyline at ``d`` from vertex 0 to the point at ``s``."""
        i, f = self.locate(np.array([s]))
        i, f = int(i[0]), float(f[0])
        return self.offset_length(i, d) + f * (self.L[i] + d * (self.k1[i] - self.k0[i]))


# --------------------------------------------------------------------------------------
# Quads
# --------------------------------------------------------------------------------------


@dataclass
class Quads:
    """Planar convex quads of a scene (map frame), with what the shader needs per quad."""

    corners: np.ndarray  # (Q, 4, 3) in order around the quad
    normal: np.ndarray  # (Q, 3) unit, pointing to the side the quad is seen from
    material: np.ndarray  # (Q,) int
    obj: np.ndarray  # (Q,) int, row of the material's parameter table (building, car, ...)
    face: np.ndarray  # (Q,) int, FACE_* for boxes, 0 otherwise
    mapping: np.ndarray  # (Q,) int, MAP_*
    origin: np.ndarray  # (Q, 3)
    e1: np.ndarray  # (Q, 3)
    e2: np.ndarray  # (Q, 3)
    uv_shift: np.ndarray  # (Q, 2)
    street: np.ndarray  # (Q, 4): S_i, L_i, k0_i, k1_i of MAP_STREET quads
    far: np.ndarray  # (Q,) cull distance

    def __len__(self) -> int:
        return len(self.material)


class _QuadList:
    def __init__(self) -> None:
        self.rows: dict[str, list] = {k: [] for k in Quads.__dataclass_fields__}

    def add(self, corners, normal, material, obj=0, face=0, mapping=MAP_PLANAR, origin=None, e1=None, e2=None,
            uv_shift=(0.0, 0.0), street=(0.0, 1.0, 0.0, 0.0), far=FAR_STREET) -> None:
        corners = np.asarray(corners, dtype=np.float64)
        r = self.rows
        r["corners"].append(corners)
        r["normal"].append(np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal))
        r["material"].append(material)
        r["obj"].append(obj)
        r["face"].append(face)
        r["mapping"].append(mapping)
        r["origin"].append(corners[0] if origin is None else np.asarray(origin, dtype=np.float64))
        r["e1"].append(np.asarray(e1, dtype=np.float64))
        r["e2"].append(np.asarray(e2, dtype=np.float64))
        r["uv_shift"].append(np.asarray(uv_shift, dtype=np.float64))
        r["street"].append(np.asarray(street, dtype=np.float64))
        r["far"].append(far)

    def build(self) -> Quads:
        r = self.rows
        return Quads(
            corners=np.stack(r["corners"]),
            normal=np.stack(r["normal"]),
            material=np.asarray(r["material"], dtype=np.int64),
            obj=np.asarray(r["obj"], dtype=np.int64),
            face=np.asarray(r["face"], dtype=np.int64),
            mapping=np.asarray(r["mapping"], dtype=np.int64),
            origin=np.stack(r["origin"]),
            e1=np.stack(r["e1"]),
            e2=np.stack(r["e2"]),
            uv_shift=np.stack(r["uv_shift"]),
            street=np.stack(r["street"]),
            far=np.asarray(r["far"], dtype=np.float64),
        )


def _xyz(xz: np.ndarray, y: float) -> np.ndarray:
    """(..., 2) map (x, z) at height coordinate y -> (..., 3)."""
    xz = np.asarray(xz, dtype=np.float64)
    return np.stack([xz[..., 0], np.full(xz.shape[:-1], y), xz[..., 1]], -1)


UP = np.array([0.0, -1.0, 0.0])


def _add_box(quads: _QuadList, centre_xz, fwd_xz, length, width, y_bottom, height, material, obj, far) -> None:
    """An oriented box standing on the plane y = y_bottom: four sides and the top (no bottom).

    Face coordinates: sides u from the back (0) to the front (length), front/back u across
    from the left (0) to the right (width), v up from the bottom; top u forward, v right.
    """
    f = np.array([fwd_xz[0], 0.0, fwd_xz[1]]) / np.hypot(*fwd_xz)
    r = np.array([f[2], 0.0, -f[0]])  # right-hand side
    c = np.array([centre_xz[0], y_bottom, centre_xz[1]])
    hl, hw = 0.5 * length, 0.5 * width
    top = UP * height
    bl = c - f * hl - r * hw  # back-left-bottom
    br = c - f * hl + r * hw
    fl = c + f * hl - r * hw
    fr = c + f * hl + r * hw
    sides = [
        (FACE_RIGHT, [br, fr, fr + top, br + top], r, br, f),
        (FACE_LEFT, [bl, bl + top, fl + top, fl], -r, bl, f),
        (FACE_FRONT, [fl, fl + top, fr + top, fr], f, fl, r),
        (FACE_BACK, [bl, br, br + top, bl + top], -f, bl, r),
    ]
    for face, corners, normal, origin, e1 in sides:
        quads.add(corners, normal, material, obj, face, MAP_PLANAR, origin, e1, UP, far=far)
    quads.add([bl + top, fl + top, fr + top, br + top], UP, material, obj, FACE_TOP, MAP_PLANAR, bl + top, f, r, far=far)


# --------------------------------------------------------------------------------------
# Scene
# --------------------------------------------------------------------------------------


@dataclass
class Scene:
    """A procedural street: quads plus the parameter tables their materials read."""

    style: StreetStyle
    centreline: Centreline
    ribbon: Ribbon
    quads: Quads
    buildings: dict[str, np.ndarray]  # per-building columns (see _building_table)
    cars: dict[str, np.ndarray]
    crosswalks: np.ndarray  # (C,) s of each crosswalk's start
    texture_seed: int
    extent: tuple[float, float] = (0.0, 0.0)  # s range that holds geometry


def _building_row(rng: np.random.Generator, style: StreetStyle, width: float) -> dict[str, object]:
    kind = int(rng.choice([0, 0, 1, 2]))  # plaster, plaster, brick, panels
    lo, hi = style.building_height
    height = float(rng.uniform(lo, hi))
    if kind == 1:
        colour = _hsv(rng.uniform(0.0, 0.08), rng.uniform(0.35, 0.6), rng.uniform(0.45, 0.7))
    else:
        hue = style.building_hue + rng.normal(0, 0.12)
        colour = _hsv(hue, style.building_saturation * rng.uniform(0.4, 1.3), rng.uniform(0.5, 0.9))
    floor_h = float(rng.uniform(2.8, 3.5))
    ground_h = float(rng.uniform(3.2, 4.6))
    spacing = float(rng.uniform(1.8, 3.6))
    win_w = float(min(rng.uniform(0.8, 1.8), spacing - 0.5))
    n_cols = max(1, int((width - 1.0) // spacing))
    return {
        "kind": kind,
        "height": height,
        "colour": colour,
        "trim": colour * rng.uniform(0.55, 1.25) if rng.random() < 0.7 else np.full(3, rng.uniform(0.3, 0.85)),
        "floor_h": floor_h,
        "ground_h": ground_h,
        "spacing": spacing,
        "win_w": win_w,
        "win_h": float(rng.uniform(1.1, min(1.9, floor_h - 0.8))),
        "sill": float(rng.uniform(0.6, 1.0)),
        "u_off": 0.5 * (width - n_cols * spacing) + 0.5 * (spacing - win_w),  # centres the window grid
        "glass": _hsv(rng.uniform(0.5, 0.65), rng.uniform(0.1, 0.4), rng.uniform(0.12, 0.3)),
        "frame": np.full(3, rng.uniform(0.2, 0.9)),
        "frame_w": float(rng.uniform(0.05, 0.12)),
        "shop": int(rng.random() < 0.4),
        "door_u": float(rng.uniform(0.5, max(0.6, width - 1.8))),
        "panel": float(rng.uniform(1.2, 3.0)),
        "salt": int(rng.integers(0, 2**31)),
        "width": width,
    }


def _table(rows: list[dict[str, object]]) -> dict[str, np.ndarray]:
    """Rows of parameters -> columns; floats as float32, the shader's working precision."""
    if not rows:
        return {}
    out = {}
    for k in rows[0]:
        col = np.asarray([r[k] for r in rows])
        out[k] = col.astype(np.float32) if col.dtype.kind == "f" else col
    return out


def _add_buildings(quads: _QuadList, ribbon: Ribbon, style: StreetStyle, rng: np.random.Generator,
                   side: float, s0: float, s1: float, rows: list[dict[str, object]]) -> None:
    """Buildings along one side (side = +1 right, -1 left) between arclengths s0 and s1."""
    base_d = style.road_half_width + style.sidewalk_width
    depth = 12.0
    s = s0
    while s < s1:
        width = float(rng.uniform(7.0, 28.0))
        setback = 0.0 if rng.random() < 0.6 else float(rng.uniform(0.3, style.max_setback))
        a_end = s + width
        d = side * (base_d + setback)
        # Front facade, one flat piece per ribbon segment; u runs along the offset polyline
        # from the building's start (in curves it is longer or shorter than along the
        # centreline), v is the height above the road.
        start_len = ribbon.offset_arclength(s, d)
        row = _building_row(rng, style, ribbon.offset_arclength(a_end, d) - start_len)
        b = len(rows)
        rows.append(row)
        height = row["height"]
        cuts = ribbon.breakpoints(s, a_end)
        pts = ribbon.point(cuts, np.full(len(cuts), d))
        for j in range(len(cuts) - 1):
            i = int(ribbon.locate(np.array([0.5 * (cuts[j] + cuts[j + 1])]))[0][0])
            p0, p1 = _xyz(pts[j], 0.0), _xyz(pts[j + 1], 0.0)
            normal = -side * np.array([ribbon.nrm[i, 0], 0.0, ribbon.nrm[i, 1]])
            vi = _xyz(ribbon.V[i], 0.0)
            dir3 = np.array([ribbon.dir[i, 0], 0.0, ribbon.dir[i, 1]])
            shift = ribbon.offset_length(i, d) - start_len - d * ribbon.k0[i]
            quads.add([p0, p1, p1 + UP * height, p0 + UP * height], normal, FACADE, b, 0, MAP_PLANAR,
                      vi, dir3, UP, uv_shift=(shift, 0.0), far=FAR_STREET)
        # Side walls at both ends: planes of constant s, from the facade 12 m back.
        for s_end, sgn in ((s, -1.0), (a_end, 1.0)):
            m = ribbon.offset_direction(np.array([s_end]))[0]
            m = m / np.linalg.norm(m)
            p_front = _xyz(ribbon.point(np.array([s_end]), np.array([d]))[0], 0.0)
            back = p_front + side * depth * np.array([m[0], 0.0, m[1]])
            i = int(ribbon.locate(np.array([s_end]))[0][0])
            normal = np.array([m[1], 0.0, -m[0]])
            if np.dot(normal, [ribbon.dir[i, 0], 0.0, ribbon.dir[i, 1]]) * sgn < 0:
                normal = -normal
            e1 = side * np.array([m[0], 0.0, m[1]])
            quads.add([p_front, back, back + UP * height, p_front + UP * height], normal, SIDEWALL, b, 0,
                      MAP_PLANAR, p_front, e1, UP, far=FAR_STREET)
        s = a_end


def _car_row(rng: np.random.Generator) -> dict[str, object]:
    van = rng.random() < 0.15
    palette = [(0.85, 0.85, 0.85), (0.08, 0.08, 0.09), (0.55, 0.56, 0.58), (0.62, 0.1, 0.08), (0.1, 0.2, 0.5),
               (0.3, 0.32, 0.35), (0.75, 0.72, 0.62), (0.15, 0.35, 0.2), (0.85, 0.55, 0.1)]
    colour = np.asarray(palette[int(rng.integers(len(palette)))]) * rng.uniform(0.9, 1.1)
    length = float(rng.uniform(4.6, 5.4) if van else rng.uniform(3.8, 4.9))
    width = float(rng.uniform(1.85, 2.0) if van else rng.uniform(1.65, 1.85))
    body_h = float(rng.uniform(1.8, 2.2) if van else rng.uniform(0.85, 1.05))
    cab_len = float(length * rng.uniform(0.45, 0.58))
    return {
        "van": int(van),
        "colour": np.clip(colour, 0.02, 0.95),
        "length": length,
        "width": width,
        "body_h": body_h,
        "cab_len": cab_len,
        "cab_w": width - 0.16,
        "cab_h": float(rng.uniform(0.4, 0.5)),
        "cab_shift": float(rng.uniform(-0.35, 0.0)),  # cabin a little behind the middle
        "glass": _hsv(rng.uniform(0.5, 0.62), 0.25, rng.uniform(0.06, 0.14)),
        "salt": float(rng.integers(0, 1000)),  # texture offset (not the row index: keeps prefixes stable)
    }


def _add_cars(quads: _QuadList, ribbon: Ribbon, style: StreetStyle, rng: np.random.Generator,
              side: float, s0: float, s1: float, rows: list[dict[str, object]]) -> None:
    """Cars parked along the kerb on one side."""
    s = s0 + float(rng.uniform(0.0, 6.0))
    while s < s1:
        if rng.random() > style.car_density:
            s += float(rng.uniform(4.0, 14.0))
            continue
        row = _car_row(rng)
        c = len(rows)
        rows.append(row)
        centre_s = s + 0.5 * row["length"]
        d = side * (style.road_half_width - 0.25 - 0.5 * row["width"] - rng.uniform(0.0, 0.15))
        centre = ribbon.point(np.array([centre_s]), np.array([d]))[0]
        m = ribbon.offset_direction(np.array([centre_s]))[0]
        fwd = np.array([-m[1], m[0]])  # perpendicular to the line of constant s, along +s
        if rng.random() < 0.25:
            fwd = -fwd  # parked facing the other way
        fwd = fwd + rng.normal(0.0, 0.015, 2)
        _add_box(quads, centre, fwd, row["length"], row["width"], 0.0, row["body_h"], CAR_BODY, c, FAR_CAR)
        if not row["van"]:
            f = fwd / np.linalg.norm(fwd)
            cab_centre = centre + f * row["cab_shift"]
            _add_box(quads, cab_centre, fwd, row["cab_len"], row["cab_w"], -row["body_h"], row["cab_h"],
                     CAR_CABIN, c, FAR_CAR)
        s += row["length"] + float(rng.uniform(0.6, 2.5))


def _add_props(quads: _QuadList, ribbon: Ribbon, style: StreetStyle, rng: np.random.Generator,
               side: float, s0: float, s1: float) -> None:
    """Poles and trees on the sidewalk of one side; their ``obj`` is a random texture salt."""
    lo, hi = style.prop_spacing
    y0 = -style.kerb_height
    s = s0 + float(rng.uniform(0.0, hi))
    while s < s1:
        salt = int(rng.integers(0, 1000))
        tree = rng.random() < style.tree_fraction
        if tree:
            d = side * (style.road_half_width + min(1.0, 0.45 * style.sidewalk_width))
            p = ribbon.point(np.array([s]), np.array([d]))[0]
            trunk_w = float(rng.uniform(0.22, 0.38))
            trunk_h = float(rng.uniform(2.3, 3.2))
            yaw = float(rng.uniform(0, np.pi))
            fwd = np.array([np.cos(yaw), np.sin(yaw)])
            _add_box(quads, p, fwd, trunk_w, trunk_w, y0, trunk_h + 0.3, TRUNK, salt, FAR_PROP)
            size = float(rng.uniform(2.0, 3.4))
            _add_box(quads, p, fwd, size, size * rng.uniform(0.8, 1.1), y0 - trunk_h, float(rng.uniform(2.2, 3.6)),
                     CANOPY, salt, FAR_PROP)
        else:
            d = side * (style.road_half_width + 0.45)
            p = ribbon.point(np.array([s]), np.array([d]))[0]
            m = ribbon.offset_direction(np.array([s]))[0]
            width = float(rng.uniform(0.12, 0.2))
            _add_box(quads, p, np.array([-m[1], m[0]]), width, width, y0, float(rng.uniform(4.5, 8.0)), POLE,
                     salt, FAR_PROP)
        s += float(rng.uniform(lo, hi))


def _add_street(quads: _QuadList, ribbon: Ribbon, style: StreetStyle, s0: float, s1: float) -> None:
    """Road, kerbs and sidewalks, one flat piece per ribbon segment."""
    hw, kh = style.road_half_width, style.kerb_height
    outer = hw + style.sidewalk_width + style.max_setback + 0.5  # reaches under every facade
    cuts = ribbon.breakpoints(s0, s1)
    for j in range(len(cuts) - 1):
        a, b = cuts[j], cuts[j + 1]
        i = int(ribbon.locate(np.array([0.5 * (a + b)]))[0][0])
        street = (ribbon.S[i], ribbon.L[i], ribbon.k0[i], ribbon.k1[i])
        dir3 = np.array([ribbon.dir[i, 0], 0.0, ribbon.dir[i, 1]])
        n3 = np.array([ribbon.nrm[i, 0], 0.0, ribbon.nrm[i, 1]])

        def pt(s, d, y):
            return _xyz(ribbon.point(np.array([s]), np.array([d]))[0], y)

        quads.add([pt(a, -hw, 0), pt(b, -hw, 0), pt(b, hw, 0), pt(a, hw, 0)], UP, ROAD, 0, 0, MAP_STREET,
                  _xyz(ribbon.V[i], 0.0), dir3, n3, street=street)
        for side in (-1.0, 1.0):
            quads.add([pt(a, side * hw, -kh), pt(b, side * hw, -kh), pt(b, side * outer, -kh), pt(a, side * outer, -kh)],
                      UP, SIDEWALK, 0, 0, MAP_STREET, _xyz(ribbon.V[i], -kh), dir3, n3, street=street)
            # Kerb face: u along the kerb line, v up from the road.
            d = side * hw
            shift = ribbon.offset_length(i, d) - d * ribbon.k0[i]
            quads.add([pt(a, d, 0), pt(b, d, 0), pt(b, d, -kh), pt(a, d, -kh)], -side * n3, KERB, 0, 0, MAP_PLANAR,
                      _xyz(ribbon.V[i], 0.0), dir3, UP, uv_shift=(shift, 0.0))


def build_scene(seed: np.random.SeedSequence, centreline: Centreline, style: StreetStyle,
                s0: float, s1: float) -> Scene:
    """All geometry of a street between arclengths ``s0`` and ``s1``.

    Each kind of object on each side draws from its own generator (children of ``seed``),
    so the start of a street does not depend on how far it extends.
    """
    gens = [np.random.default_rng(child) for child in seed.spawn(7)]
    ribbon = Ribbon(centreline)
    quads = _QuadList()
    _add_street(quads, ribbon, style, s0, s1)
    buildings: list[dict[str, object]] = []
    cars: list[dict[str, object]] = []
    for k, side in enumerate((1.0, -1.0)):
        g = gens[3 * k : 3 * k + 3]
        _add_buildings(quads, ribbon, style, g[0], side, s0 - float(g[0].uniform(0, 20)), s1, buildings)
        _add_cars(quads, ribbon, style, g[1], side, s0, s1, cars)
        _add_props(quads, ribbon, style, g[2], side, s0, s1)
    misc = gens[6]
    texture_seed = int(misc.integers(0, 2**31))
    crosswalks = []
    s = s0 + float(misc.uniform(30.0, 150.0))
    while s < s1:
        crosswalks.append(s)
        s += float(misc.uniform(80.0, 250.0))
    return Scene(
        style=style,
        centreline=centreline,
        ribbon=ribbon,
        quads=quads.build(),
        buildings=_table(buildings),
        cars=_table(cars),
        crosswalks=np.asarray(crosswalks, dtype=np.float64),
        texture_seed=texture_seed,
        extent=(s0, s1),
    )
