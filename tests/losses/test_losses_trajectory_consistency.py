"""Trajectory consistency: zero for consistent poses, growing with inconsistency."""

from __future__ import annotations

import pytest
import torch

from savo.geometry import mat_to_pose_vec, pose_vec_to_mat
from savo.losses import trajectory_consistency_loss


def _consistent(b=2, n_steps=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    steps = pose_vec_to_mat(torch.randn(b, n_steps, 6, generator=g) * torch.tensor([0.05] * 3 + [0.5] * 3))
    direct, composed = {}, {}
    for span in (2, 4, 8):
        starts = range(0, n_steps - span + 1)
        prods = []
        for i in starts:
            p = steps[:, i]
            for k in range(i + 1, i + span):
                p = p @ steps[:, k]
            prods.append(p)
        composed[span] = mat_to_pose_vec(torch.stack(prods, 1))
        direct[span] = composed[span].clone()
    return direct, composed


def test_consistent_poses_cost_nothing():
    direct, composed = _consistent()
    assert trajectory_consistency_loss(direct, composed) < 1e-6


def test_loss_grows_with_inconsistency():
    direct, composed = _consistent()
    noise = {s: torch.randn_like(d) for s, d in direct.items()}
    losses = [
        trajectory_consistency_loss({s: d + eps * noise[s] for s, d in direct.items()}, composed)
        for eps in (0.0, 0.01, 0.1, 1.0)
    ]
    assert all(a < b for a, b in zip(losses, losses[1:]))


def test_loss_is_l1_summed_over_components_and_spans_averaged_over_pairs():
    direct = {2: torch.zeros(1, 3, 6), 4: torch.zeros(1, 1, 6)}
    composed = {2: torch.zeros(1, 3, 6), 4: torch.zeros(1, 1, 6)}
    composed[2][0, 0] = torch.tensor([0.1, 0.0, 0.0, 0.0, 0.0, -0.2])  # one pair off by |0.1|+|0.2|
    composed[4][0, 0, 3] = 1.0
    assert torch.isclose(trajectory_consistency_loss(direct, composed), torch.tensor(0.3 / 3 + 1.0))


def test_mismatched_spans_are_rejected():
    with pytest.raises(ValueError):
        trajectory_consistency_loss({2: torch.zeros(1, 1, 6)}, {4: torch.zeros(1, 1, 6)})
