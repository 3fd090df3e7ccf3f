import math

import pytest
import torch

from motion_loss_helpers import losses_of_motion
from savo.config import load_config
from savo.geometry import pose_vec_to_mat
from savo.losses.no_slip import sideslip_penalty


def _clip_motion(vecs):
    return pose_vec_to_mat(torch.tensor(vecs, dtype=torch.float32))[None]  # (1, N, 4, 4)


def _chord_step(yaw: float, length: float, climb: float = 0.0) -> list[float]:
    """[rx, ry, rz, tx, ty, tz] of a car that turns by ``yaw`` along an arc (chord at yaw / 2)."""
    return [0.0, yaw, 0.0, length * math.sin(yaw / 2), -climb, length * math.cos(yaw / 2)]


def test_steps_along_their_chord_cost_nothing_at_any_speed_turn_or_slope():
    steps = [_chord_step(0.0, 1.0), _chord_step(0.03, 0.2), _chord_step(-0.05, 1.4, climb=0.1), _chord_step(0.02, -0.5)]
    assert float(sideslip_penalty(_clip_motion(steps))) == pytest.approx(0.0, abs=1e-6)


def test_a_lean_costs_its_sine_whatever_the_scale():
    lean = math.radians(0.5)
    for length in (0.05, 1.0, 30.0):
        straight_lean = _clip_motion([[0.0, 0.0, 0.0, length * math.sin(-lean), 0.0, length * math.cos(lean)]])
        assert float(sideslip_penalty(straight_lean, eps=0.0)) == pytest.approx(math.sin(lean), rel=1e-4)
    # Turning right by 2 degrees and stepping straight ahead is 1 degree off the chord.
    no_chord = _clip_motion([[0.0, math.radians(2.0), 0.0, 0.0, 0.0, 1.0]])
    assert float(sideslip_penalty(no_chord, eps=0.0)) == pytest.approx(math.sin(math.radians(1.0)), rel=1e-4)
    assert float(sideslip_penalty(torch.eye(4).repeat(1, 2, 1, 1))) == 0.0  # zero motion: finite, 0
    with pytest.raises(ValueError, match="T"):
        sideslip_penalty(torch.eye(4)[None])


def test_the_weighted_term_ramps_up_and_straightens_a_leaning_step():
    cfg = load_config("paper", ["loss.lambda_slip=0.2", "loss.slip_warmup_steps=100", "model.use_gan=false", "model.use_tc=false"])
    t = torch.tensor([[0.0, 0.0, 0.0, -0.02, 0.0, 1.0], [0.0, 0.0, 0.0, 0.03, 0.0, 1.0]], requires_grad=True)
    at = losses_of_motion(pose_vec_to_mat(t)[None], cfg, (0, 50, 200))
    slip = at[200]["slip"]
    assert float(slip.detach()) > 0
    base = at[0]["total"]
    assert torch.allclose(at[50]["total"], base + 0.1 * slip) and torch.allclose(at[200]["total"], base + 0.2 * slip)
    slip.backward()
    assert t.grad[0, 3] < 0 < t.grad[1, 3]  # each step pulled back towards straight ahead
    off = losses_of_motion(pose_vec_to_mat(t.detach())[None], load_config("paper", ["model.use_gan=false"]), (200,))
    assert float(off[200]["slip"]) == 0.0
