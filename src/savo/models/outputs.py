"""What :class:`savo.models.SequenceModel` returns.

For a clip of L frames and scales s = 0 .. num_scales-1 (frame conventions of
:mod:`savo.models.sequence_model`: ``T[:, i] = T_{i}_{i+1}`` maps points of frame i+1 into
frame i):

:class:`SequenceOutputs` (:meth:`SequenceModel.forward`): one fixed set of fields; a field of
a switched-off component is ``None`` (or an empty dict for the trajectory-consistency poses),
never absent. The loss terms (:mod:`savo.losses.total`) read what they need from it.

:class:`StreamOutputs` (:meth:`SequenceModel.step`, one new frame): ``disp``, ``depth``
(B, 1, H, W); ``refined_code`` (B, D) or None; ``pose_vec`` (B, 6) and ``T`` (B, 4, 4)
``T_{prev}_{new}``, None for the first frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TypedDict

import torch

__all__ = ["SequenceOutputs", "StreamOutputs"]


@dataclass
class SequenceOutputs:
    """The output of :meth:`SequenceModel.forward` over a batch of clips.

    Attributes:
        disp, depth: lists over s of (B, L, 1, H/2^s, W/2^s).
        pose_vec: (B, L-1, 6) ``[rx, ry, rz, tx, ty, tz]`` of the consecutive poses.
        T: (B, L-1, 4, 4), ``T[:, i] = T_{i}_{i+1}``, float32.
        codes, refined_codes: (B, L, D) flow codes and their LSTM refinement (None without
            ``model.use_code``; ``refined_codes`` is ``codes`` without the LSTM).
        mask: list over s of (B, L-1, 1, H/2^s, W/2^s) explainability masks of the target
            frames 1..L-1 (None without ``model.use_mask``).
        warped: list over s of (B, L-1, 3, H, W), frame i warped into frame i+1 with the
            scale-s depth upsampled to full resolution; ``valid``: the same with 1 channel,
            1 where the warp landed inside the source (both None when no K was given).
        tc_pairs: ``{span: [(i, i+span), ...]}`` (:func:`savo.models.sequence_model.tc_pairs`);
        tc_direct, tc_composed: ``{span: (B, n_span, 6)}`` the pose net's direct and the
            composed consecutive pose vectors of ``T_i_{i+span}`` (all three empty without
            ``model.use_tc``).
    """

    disp: list[torch.Tensor]
    depth: list[torch.Tensor]
    pose_vec: torch.Tensor
    T: torch.Tensor
    codes: torch.Tensor | None = None
    refined_codes: torch.Tensor | None = None
    mask: list[torch.Tensor] | None = None
    warped: list[torch.Tensor] | None = None
    valid: list[torch.Tensor] | None = None
    tc_pairs: dict[int, list[tuple[int, int]]] = field(default_factory=dict)
    tc_direct: dict[int, torch.Tensor] = field(default_factory=dict)
    tc_composed: dict[int, torch.Tensor] = field(default_factory=dict)


class StreamOutputs(TypedDict):
    """The output of :meth:`SequenceModel.step` for one new frame."""

    disp: torch.Tensor
    depth: torch.Tensor
    refined_code: torch.Tensor | None
    pose_vec: torch.Tensor | None
    T: torch.Tensor | None
