"""Validation during training on the held-out sequences (no augmentation).

Every ``train.val_every`` steps the generator (eval mode, no gradient) runs over the
first ``train.val_batches`` batches of a fixed, evenly spread subset of the validation
clips (the same clips every time, so the numbers are comparable along a run) and reports:

- ``ap``, ``pho``, ``ssim``, ``smooth``: the appearance (photometric + SSIM + mask
  regulariser) and smoothness terms of the training loss, on un-augmented clips;
- where the clips carry ``depth_gt`` (e.g. the synthetic world): the Eigen depth metrics
  ``abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3`` of every frame, with per-image median
  scaling, no Garg crop, cap 80 m (:func:`savo.eval.depth_metrics.evaluate_depth`);
- where the clips carry ``poses_gt``: the mean error of the consecutive relative poses
  ``T_{i}_{i+1}`` after one least-squares scale per clip: ``t_err`` (translation, in
  ground-truth units per frame), ``r_err_deg`` (rotation, degrees per frame).

Best-checkpoint criterion (:func:`selection_metric`): ``abs_rel`` when depth ground truth
exists, else ``ap``; lower is better.
"""

from __future__ import annotations

import dataclasses
from typing import Iterable

import numpy as np
import torch

from savo.config import Config
from savo.eval.depth_metrics import evaluate_depth
from savo.geometry import invert_pose, least_squares_scale, rotation_angle
from savo.losses.total import compute_generator_losses
from savo.models.batch import ClipBatch

#: Cap of the depth metrics during training (the usual KITTI cap).
VAL_DEPTH_CAP = 80.0

VAL_LOSS_TERMS = ("ap", "pho", "ssim", "smooth")


def selection_metric(val: dict[str, float]) -> tuple[str, float] | None:
    """(name, value) that ``best.pt`` minimises: ``abs_rel`` if present, else ``ap``."""
    for key in ("abs_rel", "ap"):
        if key in val and val[key] is not None and np.isfinite(val[key]):
            return key, float(val[key])
    return None


def evenly_spread(num_items: int, count: int) -> list[int]:
    """``count`` indices spread over ``range(num_items)`` (all of them if fewer)."""
    if count >= num_items:
        return list(range(num_items))
    return np.linspace(0, num_items - 1, count).round().astype(int).tolist()


def relative_pose_errors(T_pred: torch.Tensor, poses_gt: torch.Tensor) -> tuple[list[float], list[float]]:
    """Per-clip mean (translation error, rotation error in degrees) of consecutive poses.

    T_pred (B, L-1, 4, 4) with T_pred[:, i] = T_{i}_{i+1}; poses_gt (B, L, 4, 4)
    camera-to-world. Each clip's predicted translations are scaled by the least-squares
    scale onto the ground truth first (monocular scale is arbitrary).
    """
    gt_rel = (invert_pose(poses_gt[:, :-1].double()) @ poses_gt[:, 1:].double()).cpu()
    pred = T_pred.detach().double().cpu()
    t_errs, r_errs = [], []
    for b in range(pred.shape[0]):
        tp, tg = pred[b, :, :3, 3].numpy(), gt_rel[b, :, :3, 3].numpy()
        if not np.isfinite(tp).all() or float((tp * tp).sum()) <= 0.0:
            continue
        s = least_squares_scale(tp, tg)
        t_errs.append(float(np.linalg.norm(s * tp - tg, axis=1).mean()))
        dR = pred[b, :, :3, :3].transpose(-1, -2) @ gt_rel[b, :, :3, :3]
        r_errs.append(float(torch.rad2deg(rotation_angle(dR)).mean()))
    return t_errs, r_errs


@torch.no_grad()
def validate(
    model: torch.nn.Module,
    batches: Iterable[ClipBatch],
    cfg: Config,
    autocast=None,
) -> dict[str, float]:
    """Validation values over ``batches`` (already on the model's device); see the module doc.

    ``model`` is the bare generator (not DDP-wrapped); it is put in eval mode and back
    into train mode afterwards.
    """
    # The GAN, TC, long-span and motion-prior terms are training signals, not validation measures.
    val_cfg = dataclasses.replace(
        cfg,
        model=dataclasses.replace(cfg.model, use_gan=False, use_tc=False),
        loss=dataclasses.replace(cfg.loss, lambda_ap_span=0.0, lambda_accel=0.0, lambda_slip=0.0),
    )
    was_training = model.training
    model.eval()
    sums: dict[str, float] = {k: 0.0 for k in VAL_LOSS_TERMS}
    n_batches = 0
    gt_maps: list[np.ndarray] = []
    pred_maps: list[np.ndarray] = []
    t_errs: list[float] = []
    r_errs: list[float] = []
    try:
        for batch in batches:
            ctx = autocast() if autocast is not None else _null()
            with ctx:
                outputs = model(batch["images"], batch.get("flows"), batch["K"])
                losses = compute_generator_losses(outputs, batch, val_cfg)
            for k in VAL_LOSS_TERMS:
                sums[k] += float(losses[k].float())
            n_batches += 1
            if batch.get("depth_gt") is not None:
                gt = batch["depth_gt"].float().cpu().numpy()  # (B, L, 1, H, W)
                pred = outputs.depth[0].float().cpu().numpy()
                for b in range(gt.shape[0]):
                    for t in range(gt.shape[1]):
                        if (gt[b, t, 0] > 0).any():
                            gt_maps.append(gt[b, t, 0])
                            pred_maps.append(pred[b, t, 0])
            if batch.get("poses_gt") is not None:
                te, re = relative_pose_errors(outputs.T, batch["poses_gt"])
                t_errs += te
                r_errs += re
    finally:
        model.train(was_training)
    if n_batches == 0:
        return {}
    result: dict[str, float] = {k: v / n_batches for k, v in sums.items()}
    if gt_maps:
        finite = [(g, p) for g, p in zip(gt_maps, pred_maps) if np.isfinite(p).all()]
        if finite:
            depth = evaluate_depth(
                [g for g, _ in finite],
                [p for _, p in finite],
                max_depth=VAL_DEPTH_CAP,
                garg_crop=False,
                median_scaling=True,
                pred_is_depth=True,
            )
            result.update({k: depth[k] for k in ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")})
        else:
            result["abs_rel"] = float("nan")
    if t_errs:
        result["t_err"] = float(np.mean(t_errs))
        result["r_err_deg"] = float(np.mean(r_errs))
    return result


class _null:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
