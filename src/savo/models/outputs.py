"""What :class:`savo.models.SequenceModel` returns: the output dicts as ``TypedDict`` s.

Plain dicts at run time; the types name the keys and their shapes. For a clip of L frames
and scales s = 0 .. num_scales-1 (frame conventions of :mod:`savo.models.sequence_model`:
``T[:, i] = T_{i}_{i+1}`` maps points of frame i+1 into frame i):

:class:`SequenceOutputs` (:meth:`SequenceModel.forward`); keys of switched-off components
are absent:

- ``codes``, ``refined_codes``: (B, L, D) flow codes and their LSTM refinement (with codes);
- ``disp``, ``depth``: lists over s of (B, L, 1, H/2^s, W/2^s);
- ``pose_vec``: (B, L-1, 6) ``[rx, ry, rz, tx, ty, tz]``; ``T``: (B, L-1, 4, 4);
- ``mask``: list over s of (B, L-1, 1, H/2^s, W/2^s) for target frames 1..L-1 (with masks);
- ``warped``: list over s of (B, L-1, 3, H, W), frame i warped into frame i+1 with the
  scale-s depth upsampled to full resolution; ``valid``: the same with 1 channel (with warps);
- ``tc_pairs``: ``{span: [(i, i+span), ...]}``; ``tc_direct``, ``tc_composed``:
  ``{span: (B, n_span, 6)}`` direct and composed pose vectors of ``T_i_{i+span}`` (with TC);
- ``span_pairs``: ``[(i, j), ...]``; ``span_warped``, ``span_valid``: one-item lists (scale 0)
  of (B, n_pairs, 3 or 1, H, W), frame i warped into frame j for the long-span appearance
  loss (``loss.lambda_ap_span``; forward's ``span_warp``);
- ``back_warped``, ``back_valid``: one-item lists (scale 0) of (B, L-1, 3 or 1, H, W), frame
  i+1 warped into frame i (``loss.lambda_ap_back``; forward's ``back_warp``);
- ``succ_warped``, ``succ_valid``: lists over scales of (B, L-2, 3 or 1, ...) shaped as
  ``warped``, frame t+1 warped into frame t for t = 1..L-2 (``loss.min_reproj``; forward's
  ``successor_warp``);
- ``gc_computed``, ``gc_sampled``, ``gc_valid``: (B, L-1, 1, H, W) the two depths of each
  consecutive pair's target pixels in the source camera (``loss.lambda_gc``; forward's
  ``depth_consistency``; :func:`savo.geometry.warp_depth`).

:class:`StreamOutputs` (:meth:`SequenceModel.step`, one new frame): ``disp``, ``depth``
(B, 1, H, W); ``refined_code`` (B, D) or None; ``pose_vec`` (B, 6) and ``T`` (B, 4, 4)
``T_{prev}_{new}``, None for the first frame.
"""

from __future__ import annotations

from typing import TypedDict

import torch

__all__ = ["SequenceOutputs", "StreamOutputs"]


class _SequenceOutputsRequired(TypedDict):
    disp: list[torch.Tensor]
    depth: list[torch.Tensor]
    pose_vec: torch.Tensor
    T: torch.Tensor


class SequenceOutputs(_SequenceOutputsRequired, total=False):
    """The output of :meth:`SequenceModel.forward` (the module docstring gives the shapes)."""

    codes: torch.Tensor
    refined_codes: torch.Tensor
    mask: list[torch.Tensor]
    warped: list[torch.Tensor]
    valid: list[torch.Tensor]
    tc_pairs: dict[int, list[tuple[int, int]]]
    tc_direct: dict[int, torch.Tensor]
    tc_composed: dict[int, torch.Tensor]
    span_pairs: list[tuple[int, int]]
    span_warped: list[torch.Tensor]
    span_valid: list[torch.Tensor]
    back_warped: list[torch.Tensor]
    back_valid: list[torch.Tensor]
    succ_warped: list[torch.Tensor]
    succ_valid: list[torch.Tensor]
    gc_computed: torch.Tensor
    gc_sampled: torch.Tensor
    gc_valid: torch.Tensor


class StreamOutputs(TypedDict):
    """The output of :meth:`SequenceModel.step` for one new frame."""

    disp: torch.Tensor
    depth: torch.Tensor
    refined_code: torch.Tensor | None
    pose_vec: torch.Tensor | None
    T: torch.Tensor | None
