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


def _reference_ssim(x: torch.Tensor, y: torch.Tensor, window: int) -> torch.Tensor:
    """SSIM from its definition: 2-D box means of the reflect-padded images (avg_pool2d)."""
    import torch.nn.functional as F

    pad = ((window - 1) // 2, window // 2) * 2
    def mean(t: torch.Tensor) -> torch.Tensor:
        return F.avg_pool2d(F.pad(t, pad, mode="reflect"), window, stride=1)

    mx, my = mean(x), mean(y)
    vx, vy, cxy = mean(x * x) - mx * mx, mean(y * y) - my * my, mean(x * y) - mx * my
    c1, c2 = 0.01**2, 0.03**2
    return ((2 * mx * my + c1) * (2 * cxy + c2) / ((mx * mx + my * my + c1) * (vx + vy + c2))).clamp(-1, 1)


@pytest.mark.parametrize("window", [10, 3])
def test_ssim_matches_the_definition_with_2d_box_means(window):
    g = torch.Generator().manual_seed(0)
    x, y = torch.rand(2, 3, 24, 40, generator=g), torch.rand(2, 3, 24, 40, generator=g)
    assert torch.allclose(ssim(x, y, window), _reference_ssim(x, y, window), atol=1e-5)


def test_ssim_many_equals_one_ssim_per_image_with_the_same_gradients():
    from savo.losses.ssim import ssim_many

    g = torch.Generator().manual_seed(1)
    y = torch.rand(2, 3, 20, 36, generator=g)
    xs = [torch.rand(2, 3, 20, 36, generator=g).requires_grad_() for _ in range(3)]
    together = ssim_many(xs, y)
    sum(m.square().sum() for m in together).backward()
    grads = [x.grad.clone() for x in xs]
    for x, m, grad in zip(xs, together, grads):
        x.grad = None
        alone = ssim(x, y)
        assert torch.allclose(m, alone, atol=1e-6)
        alone.square().sum().backward()
        assert torch.allclose(x.grad, grad, atol=1e-6)


def test_ssim_many_rejects_an_image_unlike_the_target_and_no_images():
    from savo.losses.ssim import ssim_many

    y = torch.rand(1, 3, 16, 16)
    with pytest.raises(ValueError, match=r"xs\[1\].*target's shape"):
        ssim_many([torch.rand(1, 3, 16, 16), torch.rand(1, 3, 16, 8)], y)
    with pytest.raises(ValueError, match="no images"):
        ssim_many([], y)
