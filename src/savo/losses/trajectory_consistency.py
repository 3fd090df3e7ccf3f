"""Trajectory-consistency loss of Sec. 3.6:
L_TC = (1/N) sum_i sum_{span} || p_direct(i, i+span) - p_composed(i, i+span) ||_1.

``p_direct`` is the 6-vector the pose net predicts from frames (i, i+span) directly,
``p_composed`` the 6-vector of ``T_i_{i+1} @ ... @ T_{i+span-1}_{i+span}``. As in the
paper's equation the L1 norm is summed over the 6 components and over the spans, and
averaged over the pairs (and batch) of each span.
"""

from __future__ import annotations

import torch

__all__ = ["trajectory_consistency_loss"]


def trajectory_consistency_loss(direct: dict[int, torch.Tensor], composed: dict[int, torch.Tensor]) -> torch.Tensor:
    """direct, composed: {span: (B, n_span, 6)} -> scalar. Zero iff every pair agrees."""
    if not direct or set(direct) != set(composed):
        raise ValueError(
            f"trajectory_consistency_loss: need the same non-empty spans, got {sorted(direct)} and {sorted(composed)}"
        )
    terms = []
    for span in sorted(direct):
        d, c = direct[span], composed[span]
        if d.shape != c.shape or d.dim() != 3 or d.shape[-1] != 6:
            raise ValueError(
                f"trajectory_consistency_loss: span {span}: need two (B, n, 6) tensors, got {tuple(d.shape)} and {tuple(c.shape)}"
            )
        terms.append((d.float() - c.float()).abs().sum(-1).mean())
    return torch.stack(terms).sum()
