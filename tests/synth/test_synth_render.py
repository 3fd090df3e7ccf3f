"""The renderer: exact depth on the scene's surfaces, sky at depth 0, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from savo.synth import make_sequence, render_sequence, synth_intrinsics
from savo.synth.render import Renderer

H, W = 64, 192


@pytest.fixture(scope="module")
def seq():
    return make_sequence(3, 0, 12)


def test_depth_is_the_exact_distance_to_the_surface_hit(seq):
    K = synth_intrinsics(H, W)
    r = Renderer(seq.scene, K, H, W)
    q = seq.scene.quads
    for i in (0, 11):
        T = seq.path.poses[i]
        depth, quad = r.rasterize(T)
        v, u = np.nonzero(quad >= 0)
        rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, dtype=float)], 1)
        points = (rays * depth[v, u, None].astype(np.float64)) @ T[:3, :3].T + T[:3, 3]  # map frame
        ids = quad[v, u]
        off_plane = np.einsum("ni,ni->n", points - q.corners[ids, 0], q.normal[ids])
        assert np.abs(off_plane).max() < 1e-5 * depth.max()
        # The camera rides 1.65 m above the road; the bottom row sees road, kerbs or cars nearby.
        assert abs(-T[1, 3] - 1.65) < 0.02
        assert (depth[-1] > 0).all() and depth[-1].max() < 20.0


def test_sky_has_depth_zero_and_lies_above_the_horizon(seq):
    K = synth_intrinsics(H, W)
    frames = list(render_sequence(seq, H, W, range(0, 12, 4)))
    for i, rgb, depth in frames:
        assert depth.dtype == np.float32 and rgb.shape == (H, W, 3)
        sky = depth == 0
        assert sky.any() and not sky.all()
        v, u = np.nonzero(sky)
        rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, dtype=float)], 1)
        up = -(rays @ seq.path.poses[i][:3, :3].T)[:, 1]  # map y points down
        assert (up > 0).all()
        assert (rgb[sky][:, 2].astype(int) > rgb[sky][:, 0]).all()  # blue-ish sky


def test_same_seed_same_images_different_seed_different_street(seq):
    a = [f[1] for f in render_sequence(seq, H, W, range(2))]
    b = [f[1] for f in render_sequence(make_sequence(3, 0, 12), H, W, range(2))]
    c = [f[1] for f in render_sequence(make_sequence(4, 0, 12), H, W, range(2))]
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert np.abs(a[0].astype(int) - c[0].astype(int)).mean() > 10


def test_longer_sequence_starts_the_same():
    short, long = make_sequence(5, 2, 20), make_sequence(5, 2, 60)
    np.testing.assert_array_equal(short.poses, long.poses[:20])
    a = next(render_sequence(short, 32, 96))[1]
    b = next(render_sequence(long, 32, 96))[1]
    np.testing.assert_array_equal(a, b)
