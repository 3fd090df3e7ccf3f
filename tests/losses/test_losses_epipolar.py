"""The flow-epipolar loss: zero for the poses that made the flow, larger for a lean, and its
gradient turns the pose towards the flow's motion."""

import pytest
import torch

from savo.config import load_config
from savo.geometry import euler_to_matrix
from savo.losses import compute_generator_losses, epipolar_loss

H, W = 32, 96
K = torch.tensor([[55.0, 0.0, 47.5], [0.0, 56.0, 15.5], [0.0, 0.0, 1.0]])


def _pose(ry, t):
    T = torch.eye(4)
    T[:3, :3] = euler_to_matrix(torch.tensor([0.0, ry, 0.0]))
    T[:3, 3] = torch.tensor(t)
    return T


def _flow(T_src_tgt):
    """(2, H, W) normalised flow F(source, target) of a scene of depths 3-40 m."""
    v, u = torch.meshgrid(torch.arange(H, dtype=torch.float32), torch.arange(W, dtype=torch.float32), indexing="ij")
    depth = 3.0 + 37.0 * (0.5 + 0.5 * torch.sin(u / 7.0) * torch.cos(v / 5.0))
    rays = torch.stack([u, v, torch.ones_like(u)], 0).reshape(3, -1)
    X_s = (torch.linalg.inv(K) @ rays) * depth.reshape(1, -1)
    R, t = T_src_tgt[:3, :3], T_src_tgt[:3, 3:]
    q = K @ (R.T @ (X_s - t))
    p_t = (q[:2] / q[2:]).reshape(2, H, W)
    return (p_t - torch.stack([u, v], 0)) / torch.tensor([W, H]).view(2, 1, 1)


def _clip():
    poses = torch.stack([_pose(0.02, [0.05, 0.0, 1.0]), _pose(-0.01, [-0.03, 0.01, 0.8])])
    flows = torch.zeros(1, 3, 2, H, W)
    flows[0, 1], flows[0, 2] = _flow(poses[0]), _flow(poses[1])
    return flows, poses[None], K[None]


def test_zero_for_the_motion_of_the_flow_and_larger_for_a_lean():
    flows, T, K1 = _clip()
    assert float(epipolar_loss(flows, T, K1)) < 1e-3
    leaned = T.clone()
    leaned[0, :, 0, 3] += 0.04  # about 2 degrees sideways
    assert float(epipolar_loss(flows, leaned, K1)) > 0.02


def test_correspondences_that_leave_the_frame_are_ignored():
    flows, T, K1 = _clip()
    base = float(epipolar_loss(flows, T, K1))
    wild = flows.clone()
    wild[0, 1, 0, :, :5] = -1.0  # those pixels land a whole frame to the left
    assert float(epipolar_loss(wild, T, K1)) == pytest.approx(base, abs=1e-4)


def test_its_gradient_straightens_a_leaning_translation():
    flows, T, K1 = _clip()
    lean = torch.zeros(1, 2, requires_grad=True)
    opt = torch.optim.Adam([lean], lr=2e-3)
    start = None
    for _ in range(60):
        leaned = T.clone()
        leaned[0, :, 0, 3] = T[0, :, 0, 3] + 0.04 + lean[0]
        loss = epipolar_loss(flows, leaned, K1)
        start = float(loss.detach()) if start is None else start
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.3 * start
    torch.testing.assert_close(lean.detach(), torch.full((1, 2), -0.04), atol=0.01, rtol=0)


def test_shapes_are_checked_and_the_total_needs_the_flow():
    flows, T, K1 = _clip()
    with pytest.raises(ValueError, match=r"epipolar_loss: T must have shape \(1, 2, 4, 4\)"):
        epipolar_loss(flows, T[:, :1], K1)
    cfg = load_config("cpu", ["loss.lambda_epi=0.1", "loss.lambda_ap_span=0"])
    outputs = {"warped": [torch.rand(1, 2, 3, H, W)], "valid": [torch.ones(1, 2, 1, H, W)], "T": T,
               "disp": [torch.rand(1, 3, 1, H, W)], "depth": [torch.rand(1, 3, 1, H, W)]}
    batch = {"images": torch.rand(1, 3, 3, H, W), "K": K1}
    cfg.model.use_gan = cfg.model.use_tc = cfg.model.use_mask = False
    with pytest.raises(ValueError, match="loss.lambda_epi > 0 needs batch\\['flows'\\]"):
        compute_generator_losses(outputs, batch, cfg)
    terms = compute_generator_losses(outputs, {**batch, "flows": flows}, cfg)
    assert float(terms["epi"]) < 1e-3


def test_the_weight_waits_for_the_motion_to_point_forward():
    from savo.losses.total import epi_weight

    lc = load_config("cpu", ["loss.lambda_epi=0.1", "loss.epi_start_step=150", "loss.epi_ramp_steps=150"]).loss
    assert [epi_weight(lc, s) for s in (0, 149, 150)] == [0.0, 0.0, 0.0]
    assert epi_weight(lc, 225) == pytest.approx(0.05) and epi_weight(lc, 300) == epi_weight(lc, 10**6) == 0.1
    assert epi_weight(lc, None) == 0.1  # no step: after the ramp
    assert load_config("paper").loss.lambda_epi == 0.0
