"""Conditional GAN loss of Sec. 3.5 (pix2pix form), with logits and BCE.

Real samples are ``D(I_t | I_t)``, fakes ``D(I_hat_t | I_t)`` - the paper's value
function. The synthesised view is taken where the warp is valid and the target
elsewhere (:func:`composite_fake`), so the discriminator cannot win by spotting the
black out-of-view border, which no depth or pose can fix. The generator uses the
non-saturating form ``-log D(I_hat_t | I_t)``; the discriminator minimises
``-[log D(real) + log(1 - D(fake))] / 2`` (pix2pix halves D's objective).

A discriminator that cannot tell (logit 0, D = 1/2) costs both sides ``log 2``; one that
is confidently right costs itself little and the generator much:

>>> import math, torch
>>> zero = torch.zeros(4)
>>> round(discriminator_bce(zero, zero).item(), 6), round(generator_bce(zero).item(), 6), round(math.log(2), 6)
(0.693147, 0.693147, 0.693147)
>>> right_real, right_fake = torch.full((4,), 5.0), torch.full((4,), -5.0)
>>> round(discriminator_bce(right_real, right_fake).item(), 4), round(generator_bce(right_fake).item(), 4)
(0.0067, 5.0067)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from savo.utils.shapes import check_shape

__all__ = ["composite_fake", "discriminator_bce", "generator_bce"]


def composite_fake(warped: torch.Tensor, valid: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """(N, 3, H, W) warped, (N, 1, H, W) valid, (N, 3, H, W) target -> the fake image for D."""
    dims = check_shape("warped", warped, ("N", "C", "H", "W"), "composite_fake")
    check_shape("target", target, ("N", "C", "H", "W"), "composite_fake", dims, context=" like warped")
    check_shape("valid", valid, ("N", 1, "H", "W"), "composite_fake", dims)
    valid = valid.to(warped.dtype)
    return warped * valid + target.to(warped.dtype) * (1.0 - valid)


def discriminator_bce(real_logits: torch.Tensor, fake_logits: torch.Tensor) -> torch.Tensor:
    """Discriminator loss: BCE(real, 1) and BCE(fake, 0), averaged."""
    real_logits, fake_logits = real_logits.float(), fake_logits.float()
    return 0.5 * (
        F.binary_cross_entropy_with_logits(real_logits, torch.ones_like(real_logits))
        + F.binary_cross_entropy_with_logits(fake_logits, torch.zeros_like(fake_logits))
    )


def generator_bce(fake_logits: torch.Tensor) -> torch.Tensor:
    """Non-saturating generator loss -log D(fake) = BCE(fake, 1)."""
    fake_logits = fake_logits.float()
    return F.binary_cross_entropy_with_logits(fake_logits, torch.ones_like(fake_logits))
