"""Appearance loss: masked L1 + (1 - SSIM)/2 + mask regulariser."""

from __future__ import annotations

import math

import torch

from savo.losses import appearance_loss, mask_regularization, photometric_l1, ssim_dissimilarity


def test_identical_images_cost_nothing():
    img = torch.rand(2, 3, 32, 48)
    ones = torch.ones(2, 1, 32, 48)
    masks = [torch.ones(2, 1, 32 // 2**s, 48 // 2**s) for s in range(4)]
    terms = appearance_loss([img] * 4, img, [ones] * 4, masks)
    for name in ("ap", "pho", "ssim", "mask_reg"):
        assert terms[name].abs() < 1e-5, name


def test_photometric_error_counts_only_valid_pixels_and_is_mask_weighted():
    target = torch.zeros(1, 3, 8, 8)
    warped = torch.zeros(1, 3, 8, 8)
    warped[..., :, 4:] = 1.0  # right half wrong by 1
    valid = torch.ones(1, 1, 8, 8)
    assert torch.isclose(photometric_l1(warped, target, valid), torch.tensor(0.5))
    valid[..., :, 4:] = 0  # the wrong half is out of view
    assert photometric_l1(warped, target, valid) == 0
    valid[...] = 1
    mask = torch.ones(1, 1, 8, 8)
    mask[..., :, 4:] = 0.2  # the mask explains away the wrong half
    assert torch.isclose(photometric_l1(warped, target, valid, mask), torch.tensor(0.1))


def test_ssim_term_is_the_dissimilarity_and_respects_the_mask():
    torch.manual_seed(0)
    target = torch.rand(1, 3, 32, 32)
    warped = torch.rand(1, 3, 32, 32)
    valid = torch.ones(1, 1, 32, 32)
    d = ssim_dissimilarity(warped, target, valid)
    assert 0.0 < d <= 1.0
    assert ssim_dissimilarity(target, target, valid) < 1e-6
    assert torch.isclose(ssim_dissimilarity(warped, target, valid, 0.5 * torch.ones_like(valid)), 0.5 * d)


def test_mask_regulariser_is_bce_against_one():
    masks = [torch.full((1, 1, 4, 4), 0.5), torch.full((1, 1, 2, 2), 0.5)]
    assert torch.isclose(mask_regularization(masks), torch.tensor(math.log(2.0)))
    assert mask_regularization([torch.ones(1, 1, 4, 4)]) == 0


def test_appearance_combines_terms_with_alpha_and_averages_scales():
    torch.manual_seed(0)
    target = torch.rand(1, 3, 32, 32)
    good, bad = target + 0.01, torch.rand(1, 3, 32, 32)
    ones = torch.ones(1, 1, 32, 32)
    masks = [torch.full((1, 1, 32 // 2**s, 32 // 2**s), 0.8) for s in range(2)]
    terms = appearance_loss([good, bad], target, [ones, ones], masks, alpha=0.85, mask_reg_weight=0.2)
    pho = (photometric_l1(good, target, ones, 0.8 * ones) + photometric_l1(bad, target, ones, 0.8 * ones)) / 2
    dssim = (ssim_dissimilarity(good, target, ones, 0.8 * ones) + ssim_dissimilarity(bad, target, ones, 0.8 * ones)) / 2
    assert torch.isclose(terms["pho"], pho) and torch.isclose(terms["ssim"], dssim)
    expected = 0.2 * -math.log(0.8) + 0.15 * pho + 0.85 * dssim
    assert torch.isclose(terms["ap"], expected)
    no_mask = appearance_loss([good, bad], target, [ones, ones], None)
    assert no_mask["mask_reg"] == 0 and no_mask["pho"] > terms["pho"]
