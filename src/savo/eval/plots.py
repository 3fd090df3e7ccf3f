"""Figures of the evaluation: trajectory top views, devkit error-vs-length curves, depth colour maps.

Figures are drawn on matplotlib's Agg canvas (no display, no global pyplot state) and saved
atomically; the format follows the file suffix (``.png``, ``.pdf``, ``.svg``).
"""

from __future__ import annotations

import functools
import io
from pathlib import Path
from typing import Sequence

import numpy as np

from savo.utils.atomic import atomic_write_bytes

__all__ = [
    "colorize_depth",
    "save_figure",
    "plot_trajectory",
    "errors_by_length",
    "plot_errors_vs_length",
    "plot_snippet_errors",
]


def colorize_depth(
    depth: np.ndarray,
    is_disparity: bool = False,
    vmax: float | None = None,
    percentile: float = 95.0,
    vmin: float | None = None,
) -> np.ndarray:
    """Colour a depth (or disparity) map: magma of the disparity, as depth figures usually are.

    Args:
        depth: (H, W) depth (metres or network units; <= 0 or non-finite = no depth) or,
            with ``is_disparity``, disparity.
        vmax: disparity mapped to the brightest colour; default: the ``percentile``-th
            percentile of the disparity (robust to a few very near pixels).
        vmin: disparity mapped to the darkest colour; default: the smallest disparity
            (0 where any pixel has no depth). Pass both to colour several maps alike.
    Returns:
        (H, W, 3) uint8 RGB; near is bright, far is dark, no depth is black.
    """
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError(f"depth must be (H, W), got {d.shape}")
    valid = np.isfinite(d) & (d > 0)
    if is_disparity:
        disp = np.where(valid, d, np.float32(0.0))
    else:
        disp = np.divide(1.0, d, out=np.zeros_like(d), where=valid)
    if vmin is None:
        vmin = float(disp.min())
    if vmax is None:
        values = disp[valid]
        # A percentile of a regular subsample: the same colours to a grey level, a few ms
        # less a frame for a native-size map written per frame.
        values = values[:: max(1, values.size // 100_000)]
        vmax = float(np.percentile(values, percentile)) if values.size else 1.0
    scale = max(vmax - vmin, 1e-12)
    # matplotlib's lookup of a float in [0, 1] in its 256 colours: int(x * 256), at most 255.
    index = np.clip((disp - np.float32(vmin)) * np.float32(256.0 / scale), 0, 255).astype(np.uint8)
    rgb = _magma_lookup(index)
    if not valid.all():
        rgb[~valid] = 0
    return rgb


@functools.lru_cache(maxsize=1)
def _magma_table() -> np.ndarray:
    """(256, 1, 3) uint8 RGB of matplotlib's magma colour map (OpenCV's lookup-table shape)."""
    import matplotlib

    return np.ascontiguousarray(matplotlib.colormaps["magma"](np.arange(256), bytes=True)[:, None, :3])


def _magma_lookup(index: np.ndarray) -> np.ndarray:
    """(H, W) uint8 colour indices -> (H, W, 3) uint8 RGB (OpenCV's table lookup: a few times
    faster than numpy's fancy indexing on a native-size map)."""
    import cv2

    return cv2.LUT(cv2.merge([index, index, index]), _magma_table())


def save_figure(fig, path: str | Path, dpi: int = 120) -> None:
    """Render a ``matplotlib.figure.Figure`` and write it atomically to ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    path = Path(path)
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", dpi=dpi, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def _figure(size=(6.0, 5.0)):
    from matplotlib.figure import Figure

    return Figure(figsize=size)


def plot_trajectory(
    gt_positions: np.ndarray | None,
    pred_positions: Sequence[np.ndarray] | np.ndarray,
    path: str | Path,
    labels: Sequence[str] = ("Prediction",),
    title: str | None = None,
    units: str = "m",
):
    """Top view (x right, z forward) of one or more predictions against the ground truth.

    gt_positions: (N, 3), or None for a trajectory without ground truth (e.g. ``savo infer``);
    pred_positions: (M, 3) or a list of them (one per label). ``units`` labels the axes.
    Returns the ``matplotlib.figure.Figure`` written to ``path``.
    """
    preds = [pred_positions] if isinstance(pred_positions, np.ndarray) else list(pred_positions)
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    if gt_positions is not None:
        gt = np.asarray(gt_positions)
        ax.plot(gt[:, 0], gt[:, 2], "k-", lw=1.5, label="Ground truth")
    for p, label in zip(preds, labels):
        p = np.asarray(p)
        ax.plot(p[:, 0], p[:, 2], "-", lw=1.2, label=label)
    start = np.asarray(gt_positions if gt_positions is not None else preds[0])[0]
    ax.plot(start[0], start[2], "ks", ms=5, label="Start")
    ax.set_xlabel(f"x ({units})")
    ax.set_ylabel(f"z ({units})")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title)
    save_figure(fig, path)
    return fig


def errors_by_length(segments: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Average devkit errors per segment length.

    segments: (S, 5) rows of :func:`savo.eval.kitti_odometry_metrics.segment_errors`.
    Returns ``lengths`` (m), ``t_err`` (%), ``r_err`` (deg/100 m), one entry per length present.
    """
    segments = np.asarray(segments, dtype=np.float64).reshape(-1, 5)
    lengths = np.unique(segments[:, 3])
    t = np.array([segments[segments[:, 3] == L, 2].mean() * 100.0 for L in lengths])
    r = np.array([segments[segments[:, 3] == L, 1].mean() / np.pi * 180.0 * 100.0 for L in lengths])
    return lengths, t, r


def plot_errors_vs_length(segments: np.ndarray, t_path: str | Path, r_path: str | Path, label: str = "Prediction") -> None:
    """Translation (%) and rotation (deg/100 m) error against path length, as the devkit plots."""
    lengths, t, r = errors_by_length(segments)
    for path, values, ylabel in ((t_path, t, "Translation error (%)"), (r_path, r, "Rotation error (deg/100 m)")):
        fig = _figure((6.0, 4.0))
        ax = fig.add_subplot(1, 1, 1)
        ax.plot(lengths, values, "o-", label=label)
        ax.set_xlabel("Path length (m)")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        save_figure(fig, path)


def plot_snippet_errors(first_frames: np.ndarray, ate: np.ndarray, path: str | Path) -> None:
    """Snippet ATE against the snippet's first frame (where along the sequence errors grow)."""
    fig = _figure((7.0, 3.5))
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(np.asarray(first_frames), np.asarray(ate), "-", lw=0.8)
    ax.set_xlabel("First frame of the snippet")
    ax.set_ylabel("Snippet ATE (m)")
    ax.grid(True, alpha=0.3)
    save_figure(fig, path)
