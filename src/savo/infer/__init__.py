"""Online inference, export, test-time adaptation and prediction for evaluation.

- :mod:`savo.infer.engine`: the per-frame engine :class:`~savo.infer.engine.odometry.Odometry`
  (also ``savo.Odometry``) and its stages (networks, geometric pose, road scale, ...);
- :mod:`savo.infer.stream`: the ``savo infer`` run (:func:`~savo.infer.stream.run.infer_to_folder`):
  sources, the loop, per-frame records and files, resume, the summary;
- :mod:`savo.infer.evaluation`: ``predict_split_depths`` (``savo eval-depth --checkpoint``),
  ``predict_sequence``;
- :mod:`savo.infer.export`: ``export_model`` (``savo export``, ONNX / TorchScript);
- :mod:`savo.infer.adapt`: ``adapt_to_folder`` (``savo adapt``: a few minutes of
  self-supervised training on one video, then inference over it).

Names are imported lazily so that ``import savo.infer`` stays cheap.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "Odometry": "engine.odometry",
    "FrameResult": "engine.frame",
    "GeometricPoseSettings": "engine.geometric_pose",
    "InferOptions": "stream.options",
    "infer_to_folder": "stream.run",
    "open_source": "stream.sources",
    "predict_split_depths": "evaluation",
    "predict_sequence": "evaluation",
    "export_model": "export",
    "AdaptOptions": "adapt",
    "adapt_to_folder": "adapt",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"savo.infer.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'savo.infer' has no attribute {name!r}")
