import pytest
import torch

from savo.geometry import pose_vec_to_mat, warp_depth
from savo.losses.geometry_consistency import depth_inconsistency, geometry_consistency_loss

K = torch.tensor([[[60.0, 0.0, 31.5], [0.0, 60.0, 23.5], [0.0, 0.0, 1.0]]])


def _wall_depth(z: float) -> torch.Tensor:
    return torch.full((1, 1, 48, 64), z)


def test_consistent_depths_and_motion_cost_nothing():
    # A fronto-parallel wall 6 units ahead; the source camera stands 1 unit behind the
    # target (T_src_tgt moves target points 1 unit further away), so the wall is 7 away there.
    T = pose_vec_to_mat(torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, 1.0]]))
    computed, sampled, valid = warp_depth(_wall_depth(7.0), _wall_depth(6.0), T, K)
    assert valid.sum() > 0.5 * valid.numel()
    assert torch.allclose(computed[valid > 0], torch.tensor(7.0), atol=1e-5)
    assert torch.allclose(sampled[valid > 0], torch.tensor(7.0), atol=1e-5)
    assert float(geometry_consistency_loss(computed, sampled, valid)) < 1e-6


def test_a_frame_whose_depth_scale_wanders_is_penalised_by_the_ratio_and_trains_the_depth():
    # The source depth 1.5x too far: |7 - 10.5| / (7 + 10.5) = 0.2 whatever the global scale.
    T = pose_vec_to_mat(torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, 1.0]]))
    src = _wall_depth(10.5).requires_grad_()
    loss = geometry_consistency_loss(*warp_depth(src, _wall_depth(6.0), T, K))
    assert float(loss.detach()) == pytest.approx(0.2, abs=1e-5)
    loss.backward()
    assert src.grad.sum() > 0  # nearer is better
    T_scaled = T.clone()
    T_scaled[:, :3, 3] *= 3.0
    scaled = geometry_consistency_loss(*warp_depth(_wall_depth(31.5), _wall_depth(18.0), T_scaled, K))
    assert float(scaled) == pytest.approx(0.2, abs=1e-5)


def test_only_valid_pixels_count_and_bad_shapes_are_named():
    computed = torch.ones(1, 1, 2, 2)
    sampled = torch.tensor([[[[1.0, 3.0], [1.0, 1.0]]]])
    valid = torch.tensor([[[[1.0, 0.0], [1.0, 1.0]]]])
    assert float(geometry_consistency_loss(computed, sampled, valid)) == 0.0
    assert float(geometry_consistency_loss(computed, sampled, torch.ones_like(valid))) == pytest.approx(0.125)
    assert float(geometry_consistency_loss(computed, sampled, torch.zeros_like(valid))) == 0.0
    with pytest.raises(ValueError, match="sampled"):
        depth_inconsistency(computed, torch.ones(1, 1, 2, 3))
