import pytest
import torch

from motion_loss_helpers import losses_of_motion
from savo.config import load_config
from savo.geometry import pose_vec_to_mat
from savo.losses.motion_smoothness import acceleration_penalty


def _clip_motion(vecs):
    return pose_vec_to_mat(torch.tensor(vecs, dtype=torch.float32))[None]  # (1, N, 4, 4)


def test_a_steady_motion_costs_nothing_and_a_jittering_step_length_costs_its_relative_change():
    steady_turn = _clip_motion([[0.0, 0.01, 0.0, 0.02, 0.0, 1.0]] * 4)
    assert float(acceleration_penalty(steady_turn)) == pytest.approx(0.0, abs=1e-7)
    jitter = _clip_motion([[0.0, 0.0, 0.0, 0.0, 0.0, z] for z in (1.0, 1.2, 1.0)])
    # |0.2| / 1.1 twice, whatever the global scale.
    assert float(acceleration_penalty(jitter, eps=0.0)) == pytest.approx(0.2 / 1.1, rel=1e-5)
    scaled = _clip_motion([[0.0, 0.0, 0.0, 0.0, 0.0, z] for z in (0.1, 0.12, 0.1)])
    assert float(acceleration_penalty(scaled, eps=0.0)) == pytest.approx(0.2 / 1.1, rel=1e-5)
    assert float(acceleration_penalty(jitter[:, :1])) == 0.0  # a single step has no change
    with pytest.raises(ValueError, match="T"):
        acceleration_penalty(torch.eye(4)[None])


def test_the_weighted_term_ramps_up_and_pulls_the_steps_together():
    cfg = load_config("paper", ["loss.lambda_accel=0.5", "loss.accel_warmup_steps=100", "model.use_gan=false", "model.use_tc=false"])
    t = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0, 0.0, 1.3]], requires_grad=True)
    at = losses_of_motion(pose_vec_to_mat(t)[None], cfg, (0, 50, 200))
    accel = at[200]["accel"]
    assert float(accel.detach()) == pytest.approx(0.3 / (1.15 + 1e-3), rel=1e-4)
    base = at[0]["total"]
    assert torch.allclose(at[50]["total"], base + 0.25 * accel) and torch.allclose(at[200]["total"], base + 0.5 * accel)
    accel.backward()
    assert t.grad[0, 5] < 0 < t.grad[1, 5]  # the short step longer, the long one shorter
