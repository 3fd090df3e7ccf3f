"""The training objective of Sec. 3.6 and the savo preset's three added terms:

    L_final = l_ap L_ap + l_smo L_smo + l_tc L_TC                               (the paper ...)
            + l_span L_ap_span + l_accel L_accel + l_slip L_slip             (0 in the paper)
            + l_gan L_GAN                                                    (... the paper)
            + l_gd L_geo_depth + l_gr L_geo_rot + l_gt L_geo_trans         (0: savo adapt's targets)

with the paper's weights 0.75, 0.1, 0.14, 0.01 (``loss.lambda_*``). Each term reads what it
needs from the forward's :class:`savo.models.outputs.SequenceOutputs` and the data batch
(:class:`savo.models.batch.ClipBatch`: ``images`` (B, L, 3, H, W), ``K`` (B, 3, 3)):

- ``ap``: :func:`savo.losses.appearance.appearance_loss` of the consecutive warps (targets
  1..L-1, each warped from its predecessor, every scale, with the explainability masks);
  ``pho``, ``ssim``, ``mask_reg`` are its parts;
- ``smooth``: edge-aware smoothness of the disparities of all L frames
  (:mod:`savo.losses.smoothness`);
- ``tc``: trajectory consistency of the direct and composed long-span poses
  (:mod:`savo.losses.trajectory_consistency`), with ``model.use_tc``;
- ``gan_g``: the conditional GAN's generator term on the scale-0 warps, with ``model.use_gan``;
- ``ap_span``: the appearance loss (finest scale, no mask) of frame i warped into frame
  i+span with the composed consecutive poses, for the pairs of ``loss.tc_spans``
  (:func:`span_appearance`);
- ``accel``, ``slip``: the smooth-motion and no-sideslip priors on the consecutive poses
  (:mod:`savo.losses.motion_smoothness`, :mod:`savo.losses.no_slip`);
- ``geo_depth``, ``geo_rot``, ``geo_trans``: the geometric targets' terms (the depth's
  log error; the pose errors through their Huber loss, ``POSE_HUBER``;
  :mod:`savo.losses.geometric_targets`; ``savo adapt``), measured whenever the batch carries
  targets (``depth_target`` ..., :mod:`savo.data.targets`) and added to ``total`` with
  ``loss.lambda_geo_depth`` / ``lambda_geo_rot`` / ``lambda_geo_trans`` (0: a logged value only).

:func:`compute_generator_losses` returns every term, always with the same keys
(:data:`GENERATOR_TERMS`); a term that is off is a zero tensor and adds nothing to ``total``.
:func:`compute_discriminator_loss` is the discriminator's step.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from torch import nn

from savo.config import Config, LossConfig
from savo.losses.adversarial import composite_fake, discriminator_bce, generator_bce
from savo.losses.appearance import appearance_loss
from savo.losses.geometric_targets import POSE_HUBER, depth_target_error, pose_target_errors
from savo.losses.motion_smoothness import acceleration_penalty
from savo.losses.no_slip import sideslip_penalty
from savo.losses.smoothness import multiscale_smoothness
from savo.losses.trajectory_consistency import trajectory_consistency_loss
from savo.models.batch import ClipBatch
from savo.models.outputs import SequenceOutputs
from savo.models.sequence_model import chain_poses, tc_pairs, warp_frames

__all__ = [
    "compute_generator_losses", "compute_discriminator_loss", "frozen", "gan_pair", "span_appearance", "tc_weight", "ramp_weight",
]

GENERATOR_TERMS = (
    "ap", "pho", "ssim", "mask_reg", "smooth", "tc", "ap_span", "accel", "slip", "gan_g", "geo_depth", "geo_rot", "geo_trans", "total",
)


def _fold(x: torch.Tensor) -> torch.Tensor:
    return x.reshape((x.shape[0] * x.shape[1],) + tuple(x.shape[2:]))


@contextlib.contextmanager
def frozen(module: nn.Module) -> Iterator[nn.Module]:
    """Turn off ``requires_grad`` of a module's parameters inside the block, then restore it.

    Graphs built inside the block record no gradient path to those parameters, so a later
    ``backward`` leaves their ``.grad`` untouched.
    """
    params = list(module.parameters())
    flags = [p.requires_grad for p in params]
    for p in params:
        p.requires_grad_(False)
    try:
        yield module
    finally:
        for p, flag in zip(params, flags):
            p.requires_grad_(flag)


def gan_pair(outputs: SequenceOutputs, batch: ClipBatch) -> tuple[torch.Tensor, torch.Tensor]:
    """(real targets, fake synthesised targets), both (B*(L-1), 3, H, W), from scale 0."""
    targets = _fold(batch["images"][:, 1:])
    fake = composite_fake(_fold(outputs.warped[0]), _fold(outputs.valid[0]), targets)
    return targets, fake


def _discriminate(discriminator: nn.Module, real: torch.Tensor, fake: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    # Real and fake go through D in one batch so BatchNorm normalises them with the same
    # statistics (separate batches would let D tell them apart by their batch statistics).
    condition = real
    logits = discriminator(torch.cat([real, fake.to(real.dtype)], 0), torch.cat([condition, condition], 0))
    return logits[: real.shape[0]], logits[real.shape[0] :]


def ramp_weight(value: float, step: int, start: int = 0, length: int = 0) -> float:
    """``value`` scaled by a delayed linear ramp: 0 before ``start``, then rising linearly to
    ``value`` over ``length`` steps (``length`` 0: full weight from ``start``).

    >>> ramp_weight(0.1, 100, start=150, length=150), ramp_weight(0.1, 225, 150, 150), ramp_weight(0.1, 900, 150, 150)
    (0.0, 0.05, 0.1)
    """
    if step < start:
        return 0.0
    if length <= 0:
        return value
    return value * min(1.0, (step - start) / length)


def tc_weight(lambda_tc: float, warmup_steps: int, step: int) -> float:
    """lambda_tc at iteration ``step``: a linear ramp from 0 over ``warmup_steps`` (0: none).

    At initialisation the composed and the direct poses are both near zero, and zero
    motion satisfies the consistency exactly, so at full weight the term first pulls the
    rotations towards zero before the photometric loss has taught any motion.

    >>> tc_weight(0.14, 0, 0), tc_weight(0.14, 100, 50), tc_weight(0.14, 100, 500)
    (0.14, 0.07, 0.14)
    """
    return ramp_weight(lambda_tc, max(step, 0), 0, warmup_steps)


def span_appearance(outputs: SequenceOutputs, batch: ClipBatch, lc: LossConfig) -> torch.Tensor:
    """The appearance loss of the long-span pairs (i, i+span) of ``loss.tc_spans`` (the pairs
    of :func:`savo.models.sequence_model.tc_pairs`): frame i warped into frame i+span with the
    composed consecutive poses ``T_i_{i+1} ... T_{i+span-1}_{i+span}`` and frame i+span's
    finest depth, no mask. The longer baseline shows the rotation and the translation's
    direction several times larger than one frame's motion; the coarse scales are there for
    the depth's holes, so the finest one alone."""
    images = batch["images"]
    pairs = [p for ps in tc_pairs(images.shape[1], lc.tc_spans, lc.tc_window).values() for p in ps]
    if not pairs:
        return images.new_zeros((), dtype=torch.float32)
    src, tgt = [i for i, _ in pairs], [j for _, j in pairs]
    warped, valid = warp_frames(images, outputs.disp[:1], chain_poses(outputs.T, src, tgt), batch["K"], src, tgt)
    return appearance_loss(
        [_fold(w) for w in warped], _fold(images[:, tgt]), [_fold(v) for v in valid], None, alpha=lc.alpha_ssim, ssim_window=lc.ssim_window
    )["ap"]


def compute_generator_losses(
    outputs: SequenceOutputs,
    batch: ClipBatch,
    cfg: Config,
    discriminator: nn.Module | None = None,
    step: int | None = None,
) -> dict[str, torch.Tensor]:
    """Every generator term and their weighted sum ``total`` (a scalar to backpropagate).

    Args:
        outputs: :meth:`SequenceModel.forward` output (with warps: the forward got K).
        batch: the data batch; ``images`` (B, L, 3, H, W), ``K`` (B, 3, 3).
        cfg: the config (``cfg.loss`` weights, ``cfg.model`` switches).
        discriminator: required when ``cfg.model.use_gan``; it is frozen while the GAN
            term is built, so the generator's backward gives its parameters no gradient.
        step: the training iteration, for the warm-ups of ``lambda_tc``, ``lambda_accel``
            and ``lambda_slip`` (None: after the warm-ups).
    """
    lc, mc = cfg.loss, cfg.model
    images = batch["images"]
    if images.dim() != 5 or outputs.warped is None:
        raise ValueError("compute_generator_losses: need batch['images'] (B, L, 3, H, W) and outputs with warps")
    terms = appearance_loss(
        [_fold(w) for w in outputs.warped],
        _fold(images[:, 1:]),
        [_fold(v) for v in outputs.valid],
        [_fold(m) for m in outputs.mask] if (mc.use_mask and outputs.mask is not None) else None,
        alpha=lc.alpha_ssim,
        ssim_window=lc.ssim_window,
        mask_reg_weight=lc.mask_reg_weight,
    )
    zero = terms["ap"].new_zeros(())
    maps = outputs.disp if lc.smooth_on_disparity else outputs.depth
    terms["smooth"] = multiscale_smoothness([_fold(m) for m in maps], _fold(images))
    terms["tc"] = trajectory_consistency_loss(outputs.tc_direct, outputs.tc_composed) if mc.use_tc and outputs.tc_direct else zero
    terms["ap_span"] = span_appearance(outputs, batch, lc) if lc.lambda_ap_span > 0 else zero
    terms["accel"] = acceleration_penalty(outputs.T) if lc.lambda_accel > 0 else zero
    terms["slip"] = sideslip_penalty(outputs.T) if lc.lambda_slip > 0 else zero
    if mc.use_gan:
        if discriminator is None:
            raise ValueError("compute_generator_losses: model.use_gan is on but no discriminator was given")
        real, fake = gan_pair(outputs, batch)
        with frozen(discriminator):
            _, fake_logits = _discriminate(discriminator, real, fake)
        terms["gan_g"] = generator_bce(fake_logits)
    else:
        terms["gan_g"] = zero

    terms["geo_depth"] = terms["geo_rot"] = terms["geo_trans"] = zero
    if "depth_target" in batch:
        terms["geo_depth"], _ = depth_target_error(outputs.depth[0], batch["depth_target"], batch["depth_weight"])
    if "pose_target" in batch:
        terms["geo_rot"], terms["geo_trans"], _ = pose_target_errors(outputs.T, batch["pose_target"], batch["pose_weight"],
                                                                        huber=POSE_HUBER)

    def warm(value: float, warmup_steps: int) -> float:
        return value if step is None else ramp_weight(value, max(step, 0), 0, warmup_steps)

    terms["total"] = (
        lc.lambda_ap * terms["ap"]
        + lc.lambda_smo * terms["smooth"]
        + warm(lc.lambda_tc, lc.tc_warmup_steps) * terms["tc"]
        + lc.lambda_ap_span * terms["ap_span"]
        + warm(lc.lambda_accel, lc.accel_warmup_steps) * terms["accel"]
        + warm(lc.lambda_slip, lc.slip_warmup_steps) * terms["slip"]
        + lc.lambda_gan * terms["gan_g"]
    )
    for name, weight in (("geo_depth", lc.lambda_geo_depth), ("geo_rot", lc.lambda_geo_rot), ("geo_trans", lc.lambda_geo_trans)):
        if weight > 0:  # off: the value is logged, the total is the paper's (no term, not 0 x term)
            terms["total"] = terms["total"] + weight * terms[name]
    return {k: terms[k] for k in GENERATOR_TERMS}


def compute_discriminator_loss(discriminator: nn.Module, outputs: SequenceOutputs, batch: ClipBatch) -> dict[str, torch.Tensor]:
    """The discriminator's step on detached fakes.

    Returns ``gan_d`` (loss to backpropagate into the discriminator only) and the mean
    probabilities ``d_real`` = D(I_t | I_t) and ``d_fake`` = D(I_hat_t | I_t) (no gradient).
    """
    real, fake = gan_pair(outputs, batch)
    real_logits, fake_logits = _discriminate(discriminator, real.detach(), fake.detach())
    return {
        "gan_d": discriminator_bce(real_logits, fake_logits),
        "d_real": torch.sigmoid(real_logits.detach().float()).mean(),
        "d_fake": torch.sigmoid(fake_logits.detach().float()).mean(),
    }
