"""A smooth-motion prior on the consecutive translations (not in the paper; ``loss.lambda_accel``).

A vehicle's speed and heading change little from one frame to the next (at 10 Hz a car
that brakes hard changes its step by a few per cent), while a pose network that reads
each pair on its own makes steps whose lengths jitter by 10-15 % between neighbours
(``step_spread`` of :mod:`savo.eval.motion_diagnostics`). The term penalises the change
of the translation between consecutive steps of a clip, relative to their length:

    L_accel = mean_i ||t_{i+1} - t_i|| / ((||t_i|| + ||t_{i+1}||) / 2 + eps)

where ``t_i`` is the translation of ``T_{i}_{i+1}``. Each step is expressed in its own
first camera, so a motion with a constant twist (steady speed on a straight road or a
steady turn) has equal ``t_i`` and costs nothing. It is scale-free (monocular
translations have no metric scale), and ``eps`` keeps it finite at zero motion.
"""

from __future__ import annotations

import torch

from savo.utils.shapes import check_shape

__all__ = ["acceleration_penalty"]


def acceleration_penalty(T: torch.Tensor, eps: float = 1e-3) -> torch.Tensor:
    """Mean relative change of consecutive translations (a scalar; 0 for clips of < 3 frames).

    Args:
        T: (B, L-1, 4, 4) consecutive transforms, ``T[:, i] = T_{i}_{i+1}``.
        eps: added to the mean step length of each pair (in the translation's units).

    >>> T = torch.eye(4).repeat(1, 3, 1, 1)
    >>> T[0, :, 2, 3] = torch.tensor([1.0, 1.0, 1.5])
    >>> round(float(acceleration_penalty(T, eps=0.0)), 4)  # (0 + 0.5 / 1.25) / 2
    0.2
    """
    check_shape("T", T, ("B", "N", 4, 4), "acceleration_penalty")
    if T.shape[1] < 2:
        return T.new_zeros(())
    t = T[:, :, :3, 3].float()
    length = t.norm(dim=-1)
    change = (t[:, 1:] - t[:, :-1]).norm(dim=-1)
    return (change / (0.5 * (length[:, 1:] + length[:, :-1]) + eps)).mean()
