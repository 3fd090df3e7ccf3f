"""Trajectory-consistency loss of Sec. 3.6:
L_TC = (1/N) sum_i sum_{span} || p_direct(i, i+span) - p_composed(i, i+span) ||_1.

``p_direct`` is the 6-vector the pose net predicts from frames (i, i+span) directly,
``p_composed`` the 6-vector of ``T_i_{i+1} @ ... @ T_{i+span-1}_{i+span}``. As in the
paper's equation the L1 norm is summed over the 6 components and over the spans, and
averaged over the pairs (and batch) of each span.
"""

from __future__ import annotations

import torch

from savo.utils.shapes import check_shape

__all__ = ["trajectory_consistency_loss"]


def trajectory_consistency_loss(direct: dict[int, torch.Tensor], composed: dict[int, torch.Tensor]) -> torch.Tensor:
    """direct, composed: {span: (B, n_span, 6)} -> scalar. Zero iff every pair agrees.

    >>> z = torch.zeros(1, 2, 6)
    >>> float(trajectory_consistency_loss({2: z}, {2: z + 0.5}))  # |0.5| x 6 components per pair
    3.0
    """
    if not direct or set(direct) != set(composed):
        raise ValueError(
            f"trajectory_consistency_loss: need the same non-empty spans, got {sorted(direct)} and {sorted(composed)}"
        )
    terms = []
    for span in sorted(direct):
        d, c = direct[span], composed[span]
        dims = check_shape(f"direct[{span}]", d, ("B", "n", 6), "trajectory_consistency_loss")
        check_shape(f"composed[{span}]", c, ("B", "n", 6), "trajectory_consistency_loss", dims, context=" like direct")
        terms.append((d.float() - c.float()).abs().sum(-1).mean())
    return torch.stack(terms).sum()
