"""The batch contract: what a dataset item and a collated training batch hold.

:class:`ClipItem` is one item of :class:`savo.data.base.SequenceDataset` (a clip of L frames,
no batch axis); :class:`ClipBatch` is what the default DataLoader collation makes of B items
and what :meth:`savo.models.SequenceModel.forward`, :mod:`savo.losses.total` and the training
step read. Both are plain dicts at run time; the ``TypedDict`` s only name the keys, their
shapes and which are optional (datasets without depth or poses leave those keys out; a dataset
built with ``with_flow=False`` leaves out ``flows``).

Shapes and conventions (H x W = ``data.height`` x ``data.width``):

- ``images`` (B, L, 3, H, W) float32 in [0, 1];
- ``flows`` (B, L, 2, H, W) float32 optical flow (``data.flow_method``) ``F(I_{t-1}, I_t)`` divided by (W, H);
  ``flows[:, 0]`` pairs the first frame with the frame before the clip (zeros without one);
- ``K`` (B, 3, 3) float32 intrinsics of the images;
- ``depth_gt`` (B, L, 1, H, W) float32 metres, 0 = no measurement;
- ``poses_gt`` (B, L, 4, 4) float32 camera-to-world poses;
- ``depth_target`` / ``depth_weight`` (B, L, 1, H, W) float32 and ``pose_target`` (B, L, 4, 4) /
  ``pose_weight`` (B, L) float32: the geometric stage's targets and their confidences
  (:mod:`savo.data.targets`; ``savo adapt``), weight 0 = none;
- ``sequence`` the sequence id of each clip; ``frame_ids`` (B, L) int64.

It lives beside the models (layer 4, see docs/layers.md) because the losses read it as well
as the data layer that produces it; :mod:`savo.data` re-exports both names.
"""

from __future__ import annotations

from typing import TypedDict

import torch

__all__ = ["ClipItem", "ClipBatch"]


class _ClipItemRequired(TypedDict):
    images: torch.Tensor  # (L, 3, H, W)
    K: torch.Tensor  # (3, 3)
    sequence: str
    frame_ids: torch.Tensor  # (L,) int64


class ClipItem(_ClipItemRequired, total=False):
    """One clip, ``dataset[i]``: the keys of :class:`ClipBatch` without the batch axis."""

    flows: torch.Tensor  # (L, 2, H, W); only when the dataset computes flow
    depth_gt: torch.Tensor  # (L, 1, H, W); datasets with depth only
    poses_gt: torch.Tensor  # (L, 4, 4); datasets with poses only
    depth_target: torch.Tensor  # (L, 1, H, W); datasets with geometric targets only
    depth_weight: torch.Tensor  # (L, 1, H, W)
    pose_target: torch.Tensor  # (L, 4, 4)
    pose_weight: torch.Tensor  # (L,)


class _ClipBatchRequired(TypedDict):
    images: torch.Tensor  # (B, L, 3, H, W)
    K: torch.Tensor  # (B, 3, 3)
    sequence: list[str]
    frame_ids: torch.Tensor  # (B, L) int64


class ClipBatch(_ClipBatchRequired, total=False):
    """B collated clips (the module docstring gives every key's shape)."""

    flows: torch.Tensor  # (B, L, 2, H, W)
    depth_gt: torch.Tensor  # (B, L, 1, H, W)
    poses_gt: torch.Tensor  # (B, L, 4, 4)
    depth_target: torch.Tensor  # (B, L, 1, H, W)
    depth_weight: torch.Tensor  # (B, L, 1, H, W)
    pose_target: torch.Tensor  # (B, L, 4, 4)
    pose_weight: torch.Tensor  # (B, L)
