"""Online inference, export and prediction for evaluation.

- :class:`savo.infer.odometry.Odometry` (also ``savo.Odometry``): frame-by-frame depth and
  camera trajectory from a checkpoint;
- :mod:`savo.infer.predict`: ``infer_to_folder`` (``savo infer``), ``predict_split_depths``
  (``savo eval-depth --checkpoint``), ``predict_sequence``;
- :mod:`savo.infer.export`: ``export_model`` (``savo export``, ONNX / TorchScript);
- :mod:`savo.infer.adapt`: ``adapt_to_folder`` (``savo adapt``: a few minutes of
  self-supervised training on one video, then inference over it);
- :mod:`savo.infer.ground_scale`: metric scale from a known camera height (``--camera-height``);
- :mod:`savo.infer.geometric_pose`: the engine's geometric pose stage (essential matrix of a
  dense flow, step length from the learned depth, metric length from the road);
- :mod:`savo.infer.video_source`, :mod:`savo.infer.writers`: input streams, output files.

Names are imported lazily so that ``import savo.infer`` stays cheap.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "Odometry": "odometry",
    "FrameResult": "odometry",
    "InferOptions": "predict",
    "infer_to_folder": "predict",
    "predict_split_depths": "predict",
    "predict_sequence": "predict",
    "export_model": "export",
    "AdaptOptions": "adapt",
    "adapt_to_folder": "adapt",
    "open_source": "video_source",
    "GeometricPoseSettings": "geometric_pose",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"savo.infer.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'savo.infer' has no attribute {name!r}")
