"""The training objective of Sec. 3.6:
L_final = l_a L_ap + l_s L_smo + l_t L_TC + l_g L_GAN   (0.75, 0.1, 0.14, 0.01 in the paper),
plus ``loss.lambda_epi`` times the flow-epipolar term (:mod:`savo.losses.epipolar`) and
``loss.lambda_ap_span`` times the appearance loss of the long-span pairs (frame i warped
into i+span with the composed or direct poses, ``loss.ap_span_pose``; ``ap_span``) and
``loss.lambda_ap_back`` times that of the backward warps (frame i+1 warped into frame i with
the inverted consecutive pose; ``ap_back``) and ``loss.lambda_gc`` times the geometry
consistency of consecutive depths (:mod:`savo.losses.geometry_consistency`; ``gc``) and
``loss.lambda_accel`` times the smooth-motion prior (:mod:`savo.losses.motion_smoothness`;
``accel``) and ``loss.lambda_slip`` times the no-sideslip prior (:mod:`savo.losses.no_slip`;
``slip``), all 0 in the paper preset.

:func:`compute_generator_losses` returns every term, always with the same keys
(``ap, pho, ssim, mask_reg, automask, smooth, tc, epi, ap_span, ap_back, gc, accel, slip, gan_g, total``; ``automask`` is the
fraction of valid pixels the warp explains better than the unwarped source, a diagnostic); a switched-off component's
term is a zero tensor and adds nothing to ``total``. :func:`compute_discriminator_loss`
is the discriminator's step. Both take the dict of :meth:`SequenceModel.forward`
(:class:`savo.models.outputs.SequenceOutputs`) and the data batch
(:class:`savo.models.batch.ClipBatch`: ``images`` (B, L, 3, H, W), and ``flows`` and ``K``
for the epipolar term).

Targets are frames 1..L-1 (each warped from its predecessor, and with ``loss.min_reproj``
also from its successor, the per-pixel smaller error kept); the smoothness term
covers the disparities of all L frames; the GAN term uses the full-resolution warp
(scale 0).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from torch import nn

from savo.config import Config, LossConfig
from savo.losses.adversarial import composite_fake, discriminator_bce, generator_bce
from savo.losses.appearance import appearance_loss
from savo.losses.epipolar import epipolar_loss
from savo.losses.geometry_consistency import geometry_consistency_loss
from savo.losses.motion_smoothness import acceleration_penalty
from savo.losses.no_slip import sideslip_penalty
from savo.losses.smoothness import multiscale_smoothness
from savo.losses.trajectory_consistency import trajectory_consistency_loss
from savo.models.batch import ClipBatch
from savo.models.outputs import SequenceOutputs

__all__ = ["compute_generator_losses", "compute_discriminator_loss", "frozen", "gan_pair", "tc_weight", "epi_weight", "ramp_weight"]

GENERATOR_TERMS = ("ap", "pho", "ssim", "mask_reg", "automask", "smooth", "tc", "epi", "ap_span", "ap_back", "gc", "accel", "slip", "gan_g", "total")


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
    fake = composite_fake(_fold(outputs["warped"][0]), _fold(outputs["valid"][0]), targets)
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


def epi_weight(lc: LossConfig, step: int | None) -> float:
    """``loss.lambda_epi`` at iteration ``step`` (None: after the ramp).

    The epipolar loss pins the direction of the translation only near the right one: from a
    random initial direction (75 degrees off) its slope leads to sideways motion, whose
    horizontal epipolar lines fit a street's wall flows (a local minimum 90 degrees off).
    So it starts at ``loss.epi_start_step``, once the photometric loss has turned the
    motion forward, and ramps up over ``loss.epi_ramp_steps``.
    """
    if step is None:
        return lc.lambda_epi
    return ramp_weight(lc.lambda_epi, step, lc.epi_start_step, lc.epi_ramp_steps)


def _unmasked_appearance(warped: list[torch.Tensor], valid: list[torch.Tensor], targets: torch.Tensor, lc: LossConfig) -> torch.Tensor:
    """Appearance loss (L1 + SSIM) of extra warps (B, n, C, H, W) against ``targets`` (B*n, 3, H, W),
    without the explainability masks, which belong to the consecutive forward pairs."""
    return appearance_loss(
        [_fold(w) for w in warped], targets, [_fold(v) for v in valid], None, alpha=lc.alpha_ssim, ssim_window=lc.ssim_window
    )["ap"]


def _successor_sources(
    outputs: SequenceOutputs, images: torch.Tensor
) -> tuple[list[torch.Tensor], list[torch.Tensor], torch.Tensor]:
    """``loss.min_reproj``'s second source of the targets 1..L-1: frame t+1 warped into frame
    t (the forward's successor warps, every scale), folded like the targets. The last frame
    has no successor in the clip: its second warp is invalid everywhere and its second
    identity source is its predecessor, so its error is the forward warp's alone."""
    if "succ_warped" not in outputs:
        raise ValueError("compute_generator_losses: loss.min_reproj needs the forward's successor_warp outputs")
    warped, valid = [], []
    for w_s, v_s in zip(outputs["succ_warped"], outputs["succ_valid"]):
        warped.append(_fold(torch.cat([w_s, torch.zeros_like(w_s[:, :1])], 1)))
        valid.append(_fold(torch.cat([v_s, torch.zeros_like(v_s[:, :1])], 1)))
    n_frames = images.shape[1]
    successors = list(range(2, n_frames)) + [n_frames - 2]
    return warped, valid, _fold(images[:, successors])


def compute_generator_losses(
    outputs: SequenceOutputs,
    batch: ClipBatch,
    cfg: Config,
    discriminator: nn.Module | None = None,
    step: int | None = None,
) -> dict[str, torch.Tensor]:
    """Every generator term and their weighted sum ``total`` (a scalar to backpropagate).

    Args:
        outputs: :meth:`SequenceModel.forward` output (with warps).
        batch: the data batch; ``images`` (B, L, 3, H, W).
        cfg: the config (``cfg.loss`` weights, ``cfg.model`` switches).
        discriminator: required when ``cfg.model.use_gan``; it is frozen while the GAN
            term is built, so the generator's backward gives its parameters no gradient.
        step: the training iteration, for ``loss.tc_warmup_steps`` (None: after the warm-up).
    """
    lc, mc = cfg.loss, cfg.model
    images = batch["images"]
    if images.dim() != 5 or "warped" not in outputs:
        raise ValueError("compute_generator_losses: need batch['images'] (B, L, 3, H, W) and outputs with warps")
    b, n_frames = images.shape[:2]
    targets = _fold(images[:, 1:])
    masks = [_fold(m) for m in outputs["mask"]] if (mc.use_mask and "mask" in outputs) else None
    alternatives = _successor_sources(outputs, images) if lc.min_reproj else None
    terms = appearance_loss(
        [_fold(w) for w in outputs["warped"]],
        targets,
        [_fold(v) for v in outputs["valid"]],
        masks,
        alpha=lc.alpha_ssim,
        ssim_window=lc.ssim_window,
        mask_reg_weight=lc.mask_reg_weight,
        sources=_fold(images[:, :-1]) if lc.automask else None,
        alternatives=alternatives,
    )
    zero = terms["ap"].new_zeros(())
    maps = outputs["disp"] if lc.smooth_on_disparity else outputs["depth"]
    terms["smooth"] = multiscale_smoothness([_fold(m) for m in maps], _fold(images))
    terms["tc"] = (
        trajectory_consistency_loss(outputs["tc_direct"], outputs["tc_composed"])
        if mc.use_tc and outputs.get("tc_direct")
        else zero
    )
    w_epi = epi_weight(lc, step)
    if w_epi > 0:
        if batch.get("flows") is None:
            raise ValueError("compute_generator_losses: loss.lambda_epi > 0 needs batch['flows'] (the data's optical flow)")
        terms["epi"] = epipolar_loss(batch["flows"], outputs["T"], batch["K"])
    else:
        terms["epi"] = zero
    if lc.lambda_ap_span > 0:
        if "span_warped" not in outputs:
            raise ValueError("compute_generator_losses: loss.lambda_ap_span > 0 needs the forward's span_warp outputs")
        span_targets = _fold(images[:, [j for _, j in outputs["span_pairs"]]])
        terms["ap_span"] = _unmasked_appearance(outputs["span_warped"], outputs["span_valid"], span_targets, lc)
    else:
        terms["ap_span"] = zero
    if lc.lambda_ap_back > 0:
        if "back_warped" not in outputs:
            raise ValueError("compute_generator_losses: loss.lambda_ap_back > 0 needs the forward's back_warp outputs")
        terms["ap_back"] = _unmasked_appearance(outputs["back_warped"], outputs["back_valid"], _fold(images[:, :-1]), lc)
    else:
        terms["ap_back"] = zero
    if lc.lambda_gc > 0:
        if "gc_computed" not in outputs:
            raise ValueError("compute_generator_losses: loss.lambda_gc > 0 needs the forward's depth_consistency outputs")
        terms["gc"] = geometry_consistency_loss(_fold(outputs["gc_computed"]), _fold(outputs["gc_sampled"]), _fold(outputs["gc_valid"]))
    else:
        terms["gc"] = zero
    terms["accel"] = acceleration_penalty(outputs["T"]) if lc.lambda_accel > 0 else zero
    w_accel = lc.lambda_accel if step is None else ramp_weight(lc.lambda_accel, max(step, 0), 0, lc.accel_warmup_steps)
    terms["slip"] = sideslip_penalty(outputs["T"]) if lc.lambda_slip > 0 else zero
    w_slip = lc.lambda_slip if step is None else ramp_weight(lc.lambda_slip, max(step, 0), 0, lc.slip_warmup_steps)
    if mc.use_gan:
        if discriminator is None:
            raise ValueError("compute_generator_losses: model.use_gan is on but no discriminator was given")
        real, fake = gan_pair(outputs, batch)
        with frozen(discriminator):
            _, fake_logits = _discriminate(discriminator, real, fake)
        terms["gan_g"] = generator_bce(fake_logits)
    else:
        terms["gan_g"] = zero
    terms["total"] = (
        lc.lambda_ap * terms["ap"]
        + lc.lambda_smo * terms["smooth"]
        + (lc.lambda_tc if step is None else tc_weight(lc.lambda_tc, lc.tc_warmup_steps, step)) * terms["tc"]
        + w_epi * terms["epi"]
        + lc.lambda_ap_span * terms["ap_span"]
        + lc.lambda_ap_back * terms["ap_back"]
        + lc.lambda_gc * terms["gc"]
        + w_accel * terms["accel"]
        + w_slip * terms["slip"]
        + lc.lambda_gan * terms["gan_g"]
    )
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
