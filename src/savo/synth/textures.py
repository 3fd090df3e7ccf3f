"""World-anchored, band-limited texture primitives for the synthetic renderer.

Every function takes surface coordinates in metres and ``fw``, the width of the pixel's
footprint on the surface (metres), and returns the box-filtered value over that
footprint, so patterns fade to their mean instead of aliasing when they get smaller than
a pixel. Nothing depends on the viewing direction except through ``fw``.

- :class:`MipTile`: a periodic noise field (made in the Fourier domain, so it is
  band-limited and tiles seamlessly) with a mip pyramid, sampled trilinearly.
- :func:`box_cov`, :func:`pulse_cov`: exact box-filtered coverage of an interval and of a
  periodic pulse train (lane markings, windows, bricks, paving joints).
- :func:`cell_hash`: a deterministic random value per integer cell (per-window,
  per-brick variation).
"""

from __future__ import annotations

import numpy as np

TEXEL = 0.02  # metres per texel of the finest mip level
TILE_SIZE = 1024  # texels: a tile repeats every 20.48 m


class MipTile:
    """Zero-mean, unit-variance periodic noise with a mip pyramid.

    Args:
        rng: generator of the white noise.
        spectrum: amplitude as a function of spatial frequency (cycles per metre).
        size: texels per side (a power of two).
        texel: metres per texel at level 0.
    """

    def __init__(self, rng: np.random.Generator, spectrum, size: int = TILE_SIZE, texel: float = TEXEL):
        white = rng.standard_normal((size, size))
        F = np.fft.rfft2(white)
        fy = np.fft.fftfreq(size) * size
        fx = np.fft.rfftfreq(size) * size
        f_tile = np.sqrt(fy[:, None] ** 2 + fx[None, :] ** 2)  # cycles per tile
        period = size * texel
        F = F * spectrum(f_tile / period)
        F[0, 0] = 0.0
        levels = []
        sizes = []
        n = size
        while n >= 4:
            # Keep the frequencies that an n x n grid represents and low-pass them
            # (Gaussian, 0.14 at Nyquist): an exact band-limited downsampling.
            rows = np.r_[0 : n // 2, size - n // 2 : size]
            crop = F[rows, : n // 2 + 1] * np.exp(-0.5 * (f_tile[rows, : n // 2 + 1] / (0.25 * n)) ** 2)
            level = np.fft.irfft2(crop, s=(n, n)) * (n * n) / (size * size)
            levels.append(level)
            sizes.append(n)
            n //= 2
        scale = 1.0 / max(float(levels[0].std()), 1e-12)
        # One extra wrapped row and column per level, so a bilinear lookup needs no modulo.
        padded = [np.pad(lv * scale, ((0, 1), (0, 1)), mode="wrap").astype(np.float32).ravel() for lv in levels]
        self.flat = np.concatenate(padded)
        self.sizes = np.asarray(sizes, dtype=np.int64)
        self.offsets = np.concatenate([[0], np.cumsum([len(p) for p in padded])[:-1]]).astype(np.int64)
        self.inv_texel = (1.0 / (texel * (sizes[0] / self.sizes))).astype(np.float32)
        self.texel = texel
        self.num_levels = len(sizes)

    def _bilinear(self, u: np.ndarray, v: np.ndarray, level: np.ndarray) -> np.ndarray:
        inv = self.inv_texel[level]
        # Level samples sit at i * texel_l (the FFT resampling evaluates one continuous
        # band-limited field there), so every level is aligned with level 0.
        x = u * inv
        y = v * inv
        x0 = np.floor(x)
        y0 = np.floor(y)
        fx = x - x0
        fy = y - y0
        n = self.sizes[level]
        mask = n - 1
        idx = self.offsets[level] + (y0.astype(np.int64) & mask) * (n + 1) + (x0.astype(np.int64) & mask)
        flat = self.flat
        a = flat[idx]
        b = flat[idx + 1]
        c = flat[idx + n + 1]
        d = flat[idx + n + 2]
        top = a + fx * (b - a)
        bot = c + fx * (d - c)
        return top + fy * (bot - top)

    def sample(self, u: np.ndarray, v: np.ndarray, fw: np.ndarray) -> np.ndarray:
        """Trilinear lookup at (u, v) metres with footprint ``fw`` metres (all (N,)) -> (N,)."""
        lod = np.log2(np.maximum(fw, self.texel) * (1.0 / self.texel))
        lod = np.minimum(lod, self.num_levels - 1.001)
        base = np.floor(lod)
        level = base.astype(np.int64)
        t = lod - base
        a = self._bilinear(u, v, level)
        b = self._bilinear(u, v, level + 1)
        return a + t * (b - a)


def asphalt_spectrum(f: np.ndarray) -> np.ndarray:
    """Multi-scale grain (asphalt, concrete, paving): 1/f from 0.4 cycles/m, fine grain boosted."""
    return (1.0 + 1.5 * (1.0 - np.exp(-((f / 4.0) ** 2)))) / (f + 0.4) * np.exp(-((f / 20.0) ** 2))


def wall_spectrum(f: np.ndarray) -> np.ndarray:
    """1/f noise (plaster, stains, weathering): equal contrast per octave from 0.5 to ~12 cycles/m."""
    return 1.0 / (f + 0.5) * np.exp(-((f / 12.0) ** 2))


def leaf_spectrum(f: np.ndarray) -> np.ndarray:
    """Clumpy foliage: 1/f from 0.3 cycles/m with a bump at 2-5 cycles/m (leaf clusters)."""
    return 1.0 / (f + 0.3) * np.exp(-((f / 10.0) ** 2)) + 0.3 * np.exp(-0.5 * ((f - 3.5) / 1.5) ** 2)


class TextureBank:
    """The noise tiles of one scene, generated from its texture seed."""

    def __init__(self, seed: int, size: int = TILE_SIZE):
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)]
        self.asphalt = MipTile(rngs[0], asphalt_spectrum, size)
        self.wall = MipTile(rngs[1], wall_spectrum, size)
        self.leaf = MipTile(rngs[2], leaf_spectrum, size)


def box_cov(x: np.ndarray, lo, hi, fw: np.ndarray) -> np.ndarray:
    """Fraction of the footprint ``[x - fw/2, x + fw/2]`` inside ``[lo, hi]``."""
    h = 0.5 * fw
    return np.clip((np.minimum(x + h, hi) - np.maximum(x - h, lo)) / fw, 0.0, 1.0)


def pulse_cov(x: np.ndarray, period, width, fw: np.ndarray, phase=0.0) -> np.ndarray:
    """Fraction of the footprint inside the pulses ``[phase + k period, phase + k period + width)``.

    Exact box filter: the integral of the pulse train is ``floor(t/p) w + min(t mod p, w)``.
    """
    h = 0.5 * fw
    a = x - phase - h
    b = x - phase + h
    na = np.floor(a / period)
    nb = np.floor(b / period)
    Fa = na * width + np.minimum(a - na * period, width)
    Fb = nb * width + np.minimum(b - nb * period, width)
    return np.clip((Fb - Fa) / fw, 0.0, 1.0)


def cell_hash(i: np.ndarray, j: np.ndarray, salt) -> np.ndarray:
    """A float32 value in [0, 1) per integer cell (i, j) and salt, the same on every call."""
    def u32(a):
        # 1-d arrays, so that the wrapping multiplications are array ops (no overflow warnings).
        return np.atleast_1d(np.asarray(a).astype(np.int64) & 0xFFFFFFFF).astype(np.uint32)

    x = u32(i) * np.uint32(0x27D4EB2D)
    x ^= u32(j) * np.uint32(0x165667B1)
    x ^= u32(salt) * np.uint32(0x9E3779B1)
    x ^= x >> np.uint32(15)
    x *= np.uint32(0x2C1B3C6D)
    x ^= x >> np.uint32(12)
    x *= np.uint32(0x297A2D39)
    x ^= x >> np.uint32(15)
    return (x >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / 16777216.0)


def fade(size, fw: np.ndarray) -> np.ndarray:
    """1 when a feature of ``size`` metres spans >= 4 pixels, 0 below 2: weight of unfiltered detail."""
    return np.clip(0.5 * size / fw - 1.0, 0.0, 1.0)
