"""savo.geometry.keyframes: the rotation correction of a stretch of steps."""

from __future__ import annotations

import numpy as np
import pytest

from savo.geometry.keyframes import chain, so3_exp, so3_log, spread_rotation


def _random_steps(rng, k: int) -> np.ndarray:
    steps = np.tile(np.eye(4), (k, 1, 1))
    for T in steps:
        T[:3, :3] = so3_exp(rng.normal(0.0, 0.05, 3))
        T[:3, 3] = rng.normal(0.0, 1.0, 3)
    return steps


@pytest.mark.parametrize("k", [1, 2, 5])
def test_the_corrected_stretch_turns_by_the_target_and_keeps_its_translations(k):
    """Any steps and any target rotation: the product's rotation is the target (to rounding),
    every step's translation is untouched, each step's correction is the same angle."""
    rng = np.random.default_rng(k)
    steps = _random_steps(rng, k)
    target = chain(steps)[:3, :3] @ so3_exp(rng.normal(0.0, 0.01, 3))
    out = spread_rotation(steps, target)
    np.testing.assert_allclose(chain(out)[:3, :3], target, atol=1e-12)
    np.testing.assert_array_equal(out[:, :3, 3], steps[:, :3, 3])
    angles = [np.linalg.norm(so3_log(a[:3, :3].T @ b[:3, :3])) for a, b in zip(steps, out)]
    np.testing.assert_allclose(angles, angles[0], rtol=1e-9)


def test_a_stretch_that_already_agrees_is_unchanged():
    steps = _random_steps(np.random.default_rng(0), 3)
    np.testing.assert_allclose(spread_rotation(steps, chain(steps)[:3, :3]), steps, atol=1e-12)


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="steps"):
        spread_rotation(np.zeros((0, 4, 4)), np.eye(3))
    with pytest.raises(ValueError, match="R_0_k"):
        spread_rotation(np.eye(4)[None], np.full((3, 3), np.nan))
