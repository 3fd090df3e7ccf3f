"""SSIM with the paper's 10x10 window (and odd windows): size, identity, sensitivity."""

from __future__ import annotations

import pytest
import torch

from savo.losses import ssim


@pytest.mark.parametrize("window", [10, 3, 7])
def test_ssim_of_an_image_with_itself_is_one_and_keeps_the_size(window):
    x = torch.rand(2, 3, 32, 48)
    s = ssim(x, x, window)
    assert s.shape == x.shape
    assert torch.allclose(s, torch.ones_like(s), atol=1e-5)


def test_ssim_drops_with_distortion_and_is_symmetric():
    torch.manual_seed(0)
    x = torch.rand(1, 3, 32, 32)
    noisy = (x + 0.1 * torch.randn_like(x)).clamp(0, 1)
    noisier = (x + 0.3 * torch.randn_like(x)).clamp(0, 1)
    m1, m2 = ssim(x, noisy).mean(), ssim(x, noisier).mean()
    assert 1.0 > m1 > m2
    assert torch.allclose(ssim(x, noisy), ssim(noisy, x), atol=1e-6)


def test_ssim_is_local_to_the_window():
    x = torch.rand(1, 1, 40, 40)
    y = x.clone()
    y[..., 30:, 30:] = 0.5  # change one corner
    s = ssim(x, y, 10)
    assert torch.allclose(s[..., :20, :20], torch.ones(1, 1, 20, 20), atol=1e-5)
    assert s[..., 32:, 32:].mean() < 0.9


def test_ssim_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="same shape"):
        ssim(torch.rand(1, 3, 16, 16), torch.rand(1, 3, 16, 8))
