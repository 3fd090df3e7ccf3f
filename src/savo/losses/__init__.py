"""Losses of Sec. 3.6: appearance (L1 + SSIM + mask regulariser), edge-aware smoothness,
trajectory consistency and the conditional GAN, the preset's motion priors, and their
weighted total."""

from savo.losses.adversarial import composite_fake, discriminator_bce, generator_bce
from savo.losses.appearance import appearance_loss, mask_regularization, photometric_l1, ssim_dissimilarity
from savo.losses.smoothness import edge_aware_smoothness, multiscale_smoothness
from savo.losses.ssim import ssim
from savo.losses.total import GENERATOR_TERMS, compute_discriminator_loss, compute_generator_losses, frozen
from savo.losses.trajectory_consistency import trajectory_consistency_loss

__all__ = [
    "ssim",
    "photometric_l1",
    "ssim_dissimilarity",
    "mask_regularization",
    "appearance_loss",
    "edge_aware_smoothness",
    "multiscale_smoothness",
    "trajectory_consistency_loss",
    "composite_fake",
    "discriminator_bce",
    "generator_bce",
    "compute_generator_losses",
    "compute_discriminator_loss",
    "frozen",
    "GENERATOR_TERMS",
]
