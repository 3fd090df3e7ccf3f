"""Evaluation with the field's protocols.

- :mod:`savo.eval.velodyne`: Eigen-split ground truth from KITTI velodyne scans
  (``read_eigen_test_files``, ``export_gt_depths``, ``save_gt_depths``, ``load_gt_depths``;
  the scan reader ``generate_depth_map``, ``generate_depth_map_object`` is
  :mod:`savo.io.velodyne`, re-exported);
- :mod:`savo.eval.depth_metrics`: ``compute_depth_errors``, ``evaluate_depth`` (Garg crop,
  median scaling, caps);
- :mod:`savo.eval.snippet`: SfMLearner's 5-frame snippet ATE (Table 2);
- :mod:`savo.eval.kitti_odometry_metrics`: KITTI devkit t_err / r_err, ATE, RPE;
- :mod:`savo.eval.pose_metrics`: ``evaluate_pose`` (both protocols), full-trajectory ATE;
- :mod:`savo.eval.trajectory_match`: the frame matching and rotation angles both protocols use;
- :mod:`savo.eval.plots`: trajectory / error-vs-length figures, ``colorize_depth``;
- :mod:`savo.eval.report`, :mod:`savo.eval.tables`: the paper's tables from result JSONs.

Names are imported lazily so that ``import savo.eval`` stays cheap.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "generate_depth_map": "velodyne",
    "generate_depth_map_object": "velodyne",
    "load_velodyne_points": "velodyne",
    "read_eigen_test_files": "velodyne",
    "export_gt_depths": "velodyne",
    "save_gt_depths": "velodyne",
    "load_gt_depths": "velodyne",
    "compute_depth_errors": "depth_metrics",
    "evaluate_depth": "depth_metrics",
    "DEPTH_METRIC_KEYS": "depth_metrics",
    "snippet_errors": "snippet",
    "kitti_odometry_errors": "kitti_odometry_metrics",
    "evaluate_pose": "pose_metrics",
    "absolute_trajectory_error": "pose_metrics",
    "colorize_depth": "plots",
    "plot_trajectory": "plots",
    "plot_errors_vs_length": "plots",
    "load_results": "report",
    "render_report": "report",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"savo.eval.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'savo.eval' has no attribute {name!r}")
