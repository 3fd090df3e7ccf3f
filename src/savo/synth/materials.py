"""Albedo of every material of the synthetic street, as functions of surface coordinates.

Each function receives a :class:`Surface` (the pixels of one material: surface
coordinates ``u, v`` in metres, the pixel footprint ``fw`` in metres and the object and
face of each pixel's quad) and returns the albedo (N, 3) float32. Albedo depends only on
where a surface is hit, never on the viewpoint (except through the footprint-dependent
pre-filtering), so the world is photometrically consistent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from savo.synth import scene as S
from savo.synth.textures import TextureBank, box_cov, cell_hash, fade, pulse_cov


@dataclass
class Surface:
    u: np.ndarray  # (N,) float32 metres
    v: np.ndarray  # (N,) float32 metres
    fw: np.ndarray  # (N,) float32 pixel footprint on the surface, metres
    obj: np.ndarray  # (N,) int: row of the material's table (buildings, cars) or a random salt (poles, trees)
    face: np.ndarray  # (N,) int, FACE_* of box quads


def _rgb(*values: float) -> np.ndarray:
    return np.asarray(values, dtype=np.float32)


def _col(x: np.ndarray) -> np.ndarray:
    """(N,) weights -> (N, 1) for broadcasting against colours."""
    return x[:, None]


def road(s: Surface, sc: S.Scene, tex: TextureBank) -> np.ndarray:
    st = sc.style
    along, d, fw = s.u, s.v, s.fw
    grain = tex.asphalt.sample(along, d, fw)
    lum = np.maximum(1.0 + 0.5 * grain, 0.0)
    ad = np.abs(d)
    w = 0.14
    paint = np.zeros_like(d)
    if st.centre_line == 1:
        paint = box_cov(d, -0.5 * w, 0.5 * w, fw) * pulse_cov(along, st.dash_period, st.dash_length, fw)
    elif st.centre_line == 2:
        paint = box_cov(ad, 0.1, 0.1 + w, fw)  # double solid line
    hw = st.road_half_width
    if st.edge_lines:
        paint = np.maximum(paint, box_cov(ad, hw - 0.45, hw - 0.45 + w, fw))
    if st.lane_dividers:
        lane = box_cov(ad, 0.5 * hw - 0.5 * w, 0.5 * hw + 0.5 * w, fw) * pulse_cov(along, 6.0, 2.0, fw)
        paint = np.maximum(paint, lane)
    if len(sc.crosswalks) and len(along):
        lo, hi = float(along.min()), float(along.max())
        for c in sc.crosswalks[(sc.crosswalks > lo - 4.0) & (sc.crosswalks < hi)].tolist():
            zebra = box_cov(along, c, c + 3.5, fw) * pulse_cov(d, 1.0, 0.5, fw, phase=0.25) * box_cov(ad, -1.0, hw - 0.6, fw)
            paint = np.maximum(paint, zebra)
    paint *= np.clip(0.9 - 0.25 * grain, 0.4, 1.0)  # worn paint
    return st.asphalt * _col(lum * (1.0 - paint)) + st.paint * _col(paint)


def sidewalk(s: Surface, sc: S.Scene, tex: TextureBank) -> np.ndarray:
    st = sc.style
    along, d, fw = s.u, s.v, s.fw
    p = st.paving
    gw = 0.012
    inside = pulse_cov(along, p, p - gw, fw) * pulse_cov(d, p, p - gw, fw)
    jitter = (cell_hash(np.floor(along / p), np.floor(d / p), 11) - 0.5) * fade(p, fw)
    grain = tex.asphalt.sample(along, d + 50.0, fw)
    lum = (1.0 + 0.2 * grain) * (inside * (1.0 + 0.18 * jitter) + (1.0 - inside) * 0.65)
    return st.sidewalk * _col(np.maximum(lum, 0.0))


def kerb(s: Surface, sc: S.Scene, tex: TextureBank) -> np.ndarray:
    joint = pulse_cov(s.u, 1.0, 0.985, s.fw)
    grain = tex.asphalt.sample(s.u + 13.0, s.v, s.fw)
    return sc.style.kerb * _col(np.maximum((1.0 + 0.15 * grain) * (0.7 + 0.3 * joint), 0.0))


def _building_lum(s: Surface, B: dict[str, np.ndarray], b: np.ndarray, tex: TextureBank) -> np.ndarray:
    """Brightness pattern of the wall material: plaster, brick or concrete panels."""
    u, v, fw = s.u, s.v, s.fw
    kind = B["kind"][b]
    lum = 1.0 + 0.32 * tex.wall.sample(u, v + 100.0, fw)
    brick = kind == 1
    if brick.any():
        ub, vb, fb = u[brick], v[brick], fw[brick]
        row = np.floor(vb / 0.075)
        ushift = ub + 0.12 * (row % 2)
        inside = pulse_cov(ushift, 0.25, 0.235, fb) * pulse_cov(vb, 0.075, 0.063, fb)
        jitter = (cell_hash(np.floor(ushift / 0.25), row, B["salt"][b][brick]) - 0.5) * fade(0.075, fb)
        lum[brick] *= inside * (1.0 + 0.3 * jitter) + (1.0 - inside) * 1.35
    panel = kind == 2
    if panel.any():
        up, vp, fp = u[panel], v[panel], fw[panel]
        size = B["panel"][b][panel]
        inside = pulse_cov(up, size, size - 0.025, fp) * pulse_cov(vp, 0.5 * size, 0.5 * size - 0.025, fp)
        jitter = (cell_hash(np.floor(up / size), np.floor(vp / (0.5 * size)), B["salt"][b][panel]) - 0.5) * fade(size, fp)
        lum[panel] *= inside * (1.0 + 0.12 * jitter) + (1.0 - inside) * 0.55
    return np.maximum(lum, 0.0)


def facade(s: Surface, sc: S.Scene, tex: TextureBank) -> np.ndarray:
    B = sc.buildings
    b = s.obj
    u, v, fw = s.u, s.v, s.fw
    lum = _building_lum(s, B, b, tex)
    height, ground, floor_h = B["height"][b], B["ground_h"][b], B["floor_h"][b]
    spacing, win_w, win_h = B["spacing"][b], B["win_w"][b], B["win_h"][b]
    fr, width = B["frame_w"][b], B["width"][b]
    uw = u - B["u_off"][b]
    vw = v - ground - B["sill"][b]
    columns = pulse_cov(uw, spacing, win_w, fw)
    upper = box_cov(v, ground, height - 0.9, fw) * box_cov(u, 0.4, width - 0.4, fw)
    win = columns * pulse_cov(vw, floor_h, win_h, fw) * upper
    frame = pulse_cov(uw + fr, spacing, win_w + 2 * fr, fw) * pulse_cov(vw + fr, floor_h, win_h + 2 * fr, fw) * upper
    frame = np.maximum(frame - win, 0.0)
    # Ground floor: shop windows, or a door and windows in the upper floors' columns.
    shop = B["shop"][b] == 1
    inner = box_cov(u, 0.5, width - 0.5, fw)
    shop_win = pulse_cov(uw, 2 * spacing, 2 * spacing - 0.7, fw, phase=-0.5 * spacing) * box_cov(v, 0.45, ground - 0.55, fw)
    house_win = columns * box_cov(v, 1.0, ground - 0.8, fw)
    door = box_cov(u, B["door_u"][b], B["door_u"][b] + 1.1, fw) * box_cov(v, -1.0, 2.2, fw) * ~shop
    ground_win = np.maximum(np.where(shop, shop_win, house_win) * inner - door, 0.0)
    glass_w = win + ground_win
    cornice = box_cov(v, height - 0.45, height + 1.0, fw)
    # Per-window tint and a fake sky reflection, brighter towards the top of each pane.
    cell = cell_hash(np.floor(uw / spacing), np.floor(vw / floor_h), B["salt"][b])
    tint = 1.0 + (cell - 0.5) * 0.8 * fade(spacing, fw)
    ramp = np.clip(np.mod(vw, floor_h) / np.maximum(win_h, 0.1), 0.0, 1.0)
    wall = np.maximum(1.0 - frame - glass_w - door - cornice, 0.0)
    col = B["colour"][b] * _col(lum * wall)
    col += B["frame"][b] * _col(frame)
    col += B["glass"][b] * _col(glass_w * tint * (0.75 + 0.6 * ramp))
    col += B["trim"][b] * _col(cornice)
    col += _col(0.12 * door)
    plinth = box_cov(v, -1.0, 0.45, fw)
    ao = (0.8 + 0.2 * np.clip(v * 0.5, 0.0, 1.0)) * (1.0 - 0.3 * plinth)  # darker near the ground
    return col * _col(ao)


def sidewall(s: Surface, sc: S.Scene, tex: TextureBank) -> np.ndarray:
    B = sc.buildings
    b = s.obj
    lum = _building_lum(s, B, b, tex) * 0.92
    cornice = box_cov(s.v, B["height"][b] - 0.45, B["height"][b] + 1.0, s.fw)
    col = B["colour"][b] * _col(lum * (1.0 - cornice)) + B["trim"][b] * _col(cornice)
    return col * _col(0.8 + 0.2 * np.clip(s.v * 0.5, 0.0, 1.0))


def _disc(dist: np.ndarray, radius, fw: np.ndarray) -> np.ndarray:
    return np.clip((radius - dist) / fw + 0.5, 0.0, 1.0)


def _layer(col: np.ndarray, colour, weight: np.ndarray) -> np.ndarray:
    """Paint ``colour`` over ``col`` with coverage ``weight`` (in place)."""
    col += (np.asarray(colour, dtype=np.float32) - col) * _col(weight)
    return col


def car_body(s: Surface, sc: S.Scene, tex: TextureBank) -> np.ndarray:
    C = sc.cars
    c = s.obj
    u, v, fw = s.u, s.v, s.fw
    L, W, H = C["length"][c], C["width"][c], C["body_h"][c]
    van = C["van"][c] == 1
    grain = tex.wall.sample(u + C["salt"][c], v, fw)
    col = C["colour"][c] * _col(1.0 + 0.06 * grain)
    side = s.face <= S.FACE_LEFT
    front = s.face == S.FACE_FRONT
    back = s.face == S.FACE_BACK
    ends = front | back
    across = np.minimum(u, W - u)  # distance from the nearer side, for symmetric lamps
    # Sides: wheels, sill, door seams; vans get side windows in the front third.
    uc = np.where(u < 0.5 * L, 0.8, L - 0.8)
    dist = np.hypot(u - uc, v - 0.33)
    tyre = _disc(dist, 0.33, fw) * side
    rim = _disc(dist, 0.19, fw) * side
    seams = box_cov(u, 0.47 * L, 0.47 * L + 0.02, fw) + box_cov(u, 0.72 * L, 0.72 * L + 0.02, fw)
    dark = np.clip(box_cov(v, -1.0, 0.2, fw) * (side | ends) + seams * box_cov(v, 0.25, H - 0.05, fw) * (side & ~van), 0.0, 1.0)
    dark += box_cov(across, 0.55, 10.0, fw) * box_cov(v, 0.35, 0.6, fw) * front  # grille
    glass = box_cov(u, 0.72 * L, L - 0.3, fw) * box_cov(v, H - 0.85, H - 0.2, fw) * (side & van)
    glass += box_cov(across, 0.1, 10.0, fw) * box_cov(v, H - 0.85, H - 0.15, fw) * (front & van)
    _layer(col, (0.12, 0.12, 0.13), np.minimum(dark, 1.0))
    _layer(col, (0.9, 0.9, 0.8), box_cov(across, 0.1, 0.45, fw) * box_cov(v, 0.55, 0.75, fw) * front)  # headlights
    _layer(col, (0.7, 0.05, 0.04), box_cov(across, 0.08, 0.4, fw) * box_cov(v, 0.6, 0.8, fw) * back)  # tail lights
    _layer(col, (0.9, 0.9, 0.88), box_cov(across, 0.5 * W - 0.26, 10.0, fw) * box_cov(v, 0.22, 0.34, fw) * ends)  # plate
    _layer(col, C["glass"][c], np.minimum(glass, 1.0))
    _layer(col, (0.05, 0.05, 0.055), tyre)
    _layer(col, (0.5, 0.5, 0.52), rim)
    return col


def car_cabin(s: Surface, sc: S.Scene, tex: TextureBank) -> np.ndarray:
    C = sc.cars
    c = s.obj
    u, v, fw = s.u, s.v, s.fw
    L, W, H = C["cab_len"][c], C["cab_w"][c], C["cab_h"][c]
    side = s.face <= S.FACE_LEFT
    ends = (s.face == S.FACE_FRONT) | (s.face == S.FACE_BACK)
    pillar = box_cov(u, 0.5 * L - 0.05, 0.5 * L + 0.05, fw)
    glass_side = box_cov(u, 0.12, L - 0.12, fw) * box_cov(v, 0.05, H - 0.06, fw) * (1 - pillar) * side
    glass_end = box_cov(u, 0.08, W - 0.08, fw) * box_cov(v, 0.04, H - 0.05, fw) * ends
    g = glass_side + glass_end
    refl = 1.0 + 0.6 * np.clip(v / np.maximum(H, 0.1), 0.0, 1.0)
    return C["colour"][c] * _col(1.0 - g) + C["glass"][c] * _col(g * refl)


def pole(s: Surface, sc: S.Scene, tex: TextureBank) -> np.ndarray:
    grain = tex.wall.sample(s.u + s.obj.astype(np.float32), s.v, s.fw)
    base = box_cov(s.v, -1.0, 0.4, s.fw)
    return _rgb(0.42, 0.43, 0.45) * _col(np.maximum((1.0 + 0.08 * grain) * (1.0 - 0.4 * base), 0.0))


def trunk(s: Surface, sc: S.Scene, tex: TextureBank) -> np.ndarray:
    bark = tex.asphalt.sample(3.0 * s.u + s.obj.astype(np.float32), 0.4 * s.v, 3.0 * s.fw)
    return _rgb(0.33, 0.25, 0.17) * _col(np.maximum(1.0 + 0.35 * bark, 0.0))


def canopy(s: Surface, sc: S.Scene, tex: TextureBank) -> np.ndarray:
    leaf = tex.leaf.sample(s.u + s.obj.astype(np.float32), s.v + 3.0 * s.face.astype(np.float32), s.fw)
    hue = cell_hash(s.obj, 0, 5).astype(np.float32)
    green = _rgb(0.18, 0.36, 0.10) + _col(hue) * _rgb(0.12, 0.06, 0.0)
    return green * _col(1.0 + 0.5 * np.tanh(1.5 * leaf))


SHADERS = {
    S.ROAD: road,
    S.SIDEWALK: sidewalk,
    S.KERB: kerb,
    S.FACADE: facade,
    S.SIDEWALL: sidewall,
    S.CAR_BODY: car_body,
    S.CAR_CABIN: car_cabin,
    S.POLE: pole,
    S.TRUNK: trunk,
    S.CANOPY: canopy,
}
