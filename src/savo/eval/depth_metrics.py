"""Depth metrics of Table 1 with the Eigen-split evaluation protocol (numpy).

Protocol of :func:`evaluate_depth`, per image, as the community applies it (Eigen et al.
metrics, Garg crop, per-image median scaling; SfMLearner / Monodepth2 evaluation):

1. the prediction is resized bilinearly (``cv2.resize``, ``INTER_LINEAR``) to the size of
   the ground truth; a disparity is resized and then inverted (``depth = 1 / disp``),
   a depth map is resized directly;
2. valid pixels: ``min_depth < gt < max_depth``, inside the Garg crop when enabled
   (rows ``int(0.40810811 H) : int(0.99189189 H)``, columns
   ``int(0.03594771 W) : int(0.96405229 W)``);
3. median scaling: ``pred *= median(gt[valid]) / median(pred[valid])``;
4. the prediction is clamped to ``[min_depth, max_depth]``;
5. :func:`compute_depth_errors` on the valid pixels; the reported numbers are means over images.

``max_depth`` is the "cap" of the tables (80 m or 50 m).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Sequence

import numpy as np

from savo.errors import DataError, SavoError
from savo.io.kitti import read_depth_png

__all__ = [
    "DEPTH_METRIC_KEYS",
    "DEPTH_METRIC_TITLES",
    "GARG_CROP",
    "compute_depth_errors",
    "garg_crop_mask",
    "prediction_to_depth",
    "evaluate_depth",
    "load_predictions",
    "load_depth_png_dir",
]

#: Metric keys, in the paper's column order.
DEPTH_METRIC_KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
#: Column titles of the paper's tables, in the order of :data:`DEPTH_METRIC_KEYS`.
DEPTH_METRIC_TITLES = ("Abs Rel", "Sq Rel", "RMSE", "RMSE log", "δ<1.25", "δ<1.25²", "δ<1.25³")
#: Garg et al.'s crop as fractions (top, bottom, left, right) of the ground-truth size.
GARG_CROP = (0.40810811, 0.99189189, 0.03594771, 0.96405229)


def compute_depth_errors(gt: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    """Eigen et al.'s errors between matched positive depths.

    Args:
        gt, pred: same-shape arrays of positive depths (typically the valid pixels, 1-D).
    Returns:
        ``abs_rel = mean(|gt - pred| / gt)``, ``sq_rel = mean((gt - pred)^2 / gt)``,
        ``rmse = sqrt(mean((gt - pred)^2))``, ``rmse_log = sqrt(mean((log gt - log pred)^2))``,
        ``a1, a2, a3`` = fraction of pixels with ``max(gt/pred, pred/gt) < 1.25, 1.25^2, 1.25^3``.
    """
    gt = np.asarray(gt, dtype=np.float64)
    pred = np.asarray(pred, dtype=np.float64)
    if gt.shape != pred.shape:
        raise ValueError(f"gt {gt.shape} and pred {pred.shape} must have the same shape")
    if gt.size == 0:
        raise ValueError("no pixels to evaluate")
    if np.any(gt <= 0) or np.any(pred <= 0):
        raise ValueError("depths must be positive (apply the valid mask and clamp first)")
    ratio = np.maximum(gt / pred, pred / gt)
    diff = gt - pred
    return {
        "abs_rel": float(np.mean(np.abs(diff) / gt)),
        "sq_rel": float(np.mean(diff**2 / gt)),
        "rmse": float(np.sqrt(np.mean(diff**2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(gt) - np.log(pred)) ** 2))),
        "a1": float(np.mean(ratio < 1.25)),
        "a2": float(np.mean(ratio < 1.25**2)),
        "a3": float(np.mean(ratio < 1.25**3)),
    }


def garg_crop_mask(shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool mask of Garg et al.'s crop (on 375x1242: rows 153-370, columns 44-1196)."""
    H, W = int(shape[0]), int(shape[1])
    top, bottom, left, right = (
        int(GARG_CROP[0] * H),
        int(GARG_CROP[1] * H),
        int(GARG_CROP[2] * W),
        int(GARG_CROP[3] * W),
    )
    mask = np.zeros((H, W), dtype=bool)
    mask[top:bottom, left:right] = True
    return mask


def prediction_to_depth(pred: np.ndarray, shape: tuple[int, int], pred_is_depth: bool = False) -> np.ndarray:
    """Resize a (h, w) prediction bilinearly to ``shape`` (H, W) and return depth (float64).

    A disparity is resized first and inverted afterwards (zero disparity -> infinite depth,
    which the clamp of :func:`evaluate_depth` turns into ``max_depth``).
    """
    import cv2

    pred = np.asarray(pred, dtype=np.float32)
    if pred.ndim != 2:
        raise ValueError(f"a prediction must be (h, w), got {pred.shape}")
    H, W = int(shape[0]), int(shape[1])
    resized = pred if pred.shape == (H, W) else cv2.resize(pred, (W, H), interpolation=cv2.INTER_LINEAR)
    resized = resized.astype(np.float64)
    if pred_is_depth:
        return resized
    with np.errstate(divide="ignore"):
        return 1.0 / resized


def evaluate_depth(
    gt_depths: Sequence[np.ndarray],
    preds: Sequence[np.ndarray],
    min_depth: float = 1e-3,
    max_depth: float = 80.0,
    garg_crop: bool = True,
    median_scaling: bool = True,
    pred_is_depth: bool = False,
    return_per_image: bool = False,
) -> dict:
    """Mean depth metrics over images (the protocol of the module docstring).

    Args:
        gt_depths: N ground-truth maps (H_i, W_i) in metres, 0 (or anything outside
            ``(min_depth, max_depth)``) where there is no ground truth.
        preds: N predictions (h, w): disparities (default) or depths (``pred_is_depth``).
        min_depth, max_depth: valid ground-truth range and clamp of the prediction
            (``max_depth`` is the cap: 80 or 50 m).
        garg_crop: restrict to Garg's crop (the Eigen protocol; off for dense synthetic GT).
        median_scaling: per-image ``median(gt) / median(pred)`` scale (monocular methods).
        return_per_image: add ``per_image`` (dict of (n,) arrays) and ``ratios`` (n,).
    Returns:
        ``{abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3, n, cap}`` (means; ``n`` images
        evaluated; ``cap = max_depth``). Images with no valid ground-truth pixel are
        skipped with a warning (``n`` counts the others).
    """
    if len(gt_depths) != len(preds):
        raise SavoError(f"{len(preds)} predictions for {len(gt_depths)} ground-truth depth maps")
    if not 0 <= min_depth < max_depth:
        raise SavoError(f"need 0 <= min_depth < max_depth, got {min_depth} and {max_depth}")
    per_image: dict[str, list[float]] = {k: [] for k in DEPTH_METRIC_KEYS}
    ratios: list[float] = []
    skipped: list[int] = []
    for i, (gt, pred) in enumerate(zip(gt_depths, preds)):
        gt = np.asarray(gt, dtype=np.float64)
        if gt.ndim != 2:
            raise SavoError(f"ground-truth map {i} has shape {gt.shape}, expected (H, W)")
        pred_depth = prediction_to_depth(np.asarray(pred), gt.shape, pred_is_depth)
        valid = (gt > min_depth) & (gt < max_depth)
        if garg_crop:
            valid &= garg_crop_mask(gt.shape)
        if not valid.any():
            skipped.append(i)
            continue
        g, p = gt[valid], pred_depth[valid]
        ratio = 1.0
        if median_scaling:
            ratio = float(np.median(g) / np.median(p))
            p = p * ratio
        p = np.clip(p, min_depth, max_depth)
        for k, v in compute_depth_errors(g, p).items():
            per_image[k].append(v)
        ratios.append(ratio)
    if not ratios:
        raise SavoError(f"no image has valid ground-truth pixels in ({min_depth:g}, {max_depth:g}) m")
    if skipped:
        warnings.warn(f"{len(skipped)} image(s) without valid ground truth skipped (first: {skipped[:5]})")
    result: dict = {k: float(np.mean(per_image[k])) for k in DEPTH_METRIC_KEYS}
    result["n"] = len(ratios)
    result["cap"] = float(max_depth)
    if return_per_image:
        result["per_image"] = {k: np.asarray(v) for k, v in per_image.items()}
        result["ratios"] = np.asarray(ratios)
    return result


def load_predictions(path) -> list[np.ndarray]:
    """Read predictions saved as one ``.npy`` array (N, h, w) or (N, 1, h, w).

    Raises DataError (naming the file) when it is missing, unreadable, of another shape,
    or holds NaN / infinite values.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "prediction file not found")
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as e:
        raise DataError(path, f"not a .npy array ({e})") from None
    if not isinstance(arr, np.ndarray):
        raise DataError(path, "expected one .npy array (N, h, w), not an .npz archive")
    if arr.ndim == 4 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.ndim != 3:
        raise DataError(path, f"predictions must be (N, h, w) or (N, 1, h, w), got {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise DataError(path, f"predictions must be real numbers (float32 / float64), got dtype {arr.dtype}")
    if min(arr.shape[1:]) < 2:
        raise DataError(path, f"predictions must be maps of at least 2x2 pixels, got (N, h, w) = {arr.shape}")
    bad = ~np.isfinite(arr).reshape(len(arr), -1).all(axis=1)
    if bad.any():
        raise DataError(path, f"prediction {int(np.argmax(bad))} contains NaN or infinite values")
    return list(arr)


def load_depth_png_dir(directory) -> tuple[list[np.ndarray], list[str]]:
    """All KITTI depth PNGs of a folder (sorted by name): (maps in metres, file names)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise DataError(directory, "ground-truth depth folder not found")
    files = sorted(directory.glob("*.png"))
    if not files:
        raise DataError(directory, "no depth PNGs in the folder")
    return [read_depth_png(f) for f in files], [f.name for f in files]
