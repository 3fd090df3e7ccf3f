"""Per-pixel minimum reprojection (loss.min_reproj): each pixel is judged by the source that
explains it better, the gradient reaches only that source's warp, and a source that did not
land is never chosen."""

from __future__ import annotations

import pytest
import torch

from savo.config import load_config
from savo.losses.appearance import appearance_loss
from savo.losses.total import compute_generator_losses
from savo.models.sequence_model import SequenceModel


def _scene(seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(2, 3, 8, 12, generator=g)
    return torch.nn.functional.interpolate(coarse, size=(32, 48), mode="bilinear", align_corners=False)


def _halves(left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
    return torch.where(torch.arange(48) < 24, left, right)


def test_each_pixel_takes_the_better_source_and_only_it_gets_gradient():
    target, wrong = _scene(0), _scene(1)
    first = _halves(wrong, target).requires_grad_(True)  # right half occluded in the second source
    second = _halves(target, wrong).requires_grad_(True)  # left half occluded in the first
    ones = torch.ones(2, 1, 32, 48)
    alone = appearance_loss([first], target, [ones], alpha=0.0)
    both = appearance_loss([first], target, [ones], alpha=0.0, alternatives=([second], [ones], None))
    assert float(alone["pho"].detach()) > 0.05 and float(both["pho"].detach()) == 0.0
    # Where the second source is better (left) the first gets no gradient, and the reverse.
    mixed = appearance_loss([first], target, [ones], alpha=0.0, alternatives=([second + 0.01], [ones], None))
    mixed["pho"].backward()
    assert float(first.grad[..., :24].abs().sum()) == 0.0 and float(second.grad[..., 24:].abs().sum()) == 0.0
    assert float(second.grad[..., :24].abs().sum()) > 0


def test_a_source_that_did_not_land_is_never_chosen():
    target, wrong = _scene(2), _scene(3)
    first = wrong.clone()
    second = target.clone()  # a perfect match, but outside its source image on the left half
    ones = torch.ones(2, 1, 32, 48)
    second_valid = _halves(torch.zeros(2, 1, 32, 48), ones)
    out = appearance_loss([first], target, [ones], alpha=0.0, alternatives=([second], [second_valid], None))
    expected = (first - target).abs().mean(1, keepdim=True)[..., :24].sum() / (2 * 32 * 48)
    assert float(out["pho"]) == pytest.approx(float(expected), rel=1e-5)
    # Where the first warp did not land (right half) the second one counts, and the pixel stays
    # valid: the same sum over the same count of valid pixels.
    first_valid = _halves(ones, torch.zeros(2, 1, 32, 48))
    out = appearance_loss([first], target, [first_valid], alpha=0.0, alternatives=([second], [second_valid], None))
    assert float(out["pho"]) == pytest.approx(float(expected), rel=1e-5)
    assert float(appearance_loss([first], target, [first_valid], alpha=0.0)["pho"]) == pytest.approx(2 * float(expected), rel=1e-5)


def test_alternatives_are_shape_checked():
    target = _scene(4)
    ones = torch.ones(2, 1, 32, 48)
    with pytest.raises(ValueError, match="alternative warped"):
        appearance_loss([target], target, [ones], alternatives=([target[..., :40]], [ones], None))
    with pytest.raises(ValueError, match="one alternative"):
        appearance_loss([target], target, [ones], alternatives=([], [], None))
    with pytest.raises(ValueError, match="alternatives' sources"):
        appearance_loss([target], target, [ones], sources=target, alternatives=([target], [ones], None))


def test_min_reprojection_never_raises_the_appearance_loss_of_a_clip():
    # The minimum over two sources is at most the first source's error, pixel by pixel; the
    # last frame has no successor and keeps its one-source error.
    torch.manual_seed(0)
    overrides = ["model.encoder_channels=[8,8,8,8,8,8]", "model.code_dim=8", "model.lstm_hidden=8", "loss.lambda_ap_span=0"]
    cfg = load_config("cpu", overrides)
    cfg_min = load_config("cpu", overrides + ["loss.min_reproj=true"])
    model = SequenceModel.from_config(cfg).train()
    images = torch.rand(2, 4, 3, 32, 48)
    flows = torch.zeros(2, 4, 2, 32, 48)
    K = torch.tensor([[40.0, 0, 24], [0, 40.0, 16], [0, 0, 1]]).expand(2, 3, 3)
    with torch.no_grad():
        out = model(images, flows, K, successor_warp=True)
    one = compute_generator_losses(out, {"images": images}, cfg)
    two = compute_generator_losses(out, {"images": images}, cfg_min)
    assert float(two["ap"]) < float(one["ap"])
    with pytest.raises(ValueError, match="successor_warp"):
        compute_generator_losses(model(images, flows, K), {"images": images}, cfg_min)


def test_auto_masking_uses_the_smaller_identity_error_of_the_two_sources():
    # The successor shows the target unchanged (the camera stood still for that frame): every
    # pixel is then masked, even though the predecessor differs from the target.
    target, other = _scene(5), _scene(6)
    ones = torch.ones(2, 1, 32, 48)
    warped = target.roll(2, -1).requires_grad_(True)
    alone = appearance_loss([warped], target, [ones], sources=other)
    both = appearance_loss([warped], target, [ones], sources=other, alternatives=([warped.detach().roll(1, -2)], [ones], target))
    assert float(alone["automask"]) > 0.5 and float(both["automask"]) < 0.05
