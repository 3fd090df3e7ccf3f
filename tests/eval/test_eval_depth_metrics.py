"""Depth metrics and the Eigen protocol (Garg crop, median scaling, caps) on known answers."""

from __future__ import annotations

import numpy as np
import pytest

from savo.errors import DataError, SavoError
from savo.eval.depth_metrics import (
    DEPTH_METRIC_KEYS,
    compute_depth_errors,
    evaluate_depth,
    garg_crop_mask,
    load_predictions,
    prediction_to_depth,
)


def _gt(h=375, w=1242, seed=0):
    rng = np.random.default_rng(seed)
    gt = rng.uniform(2.0, 70.0, (h, w)).astype(np.float32)
    gt[rng.random((h, w)) < 0.9] = 0.0  # sparse, like projected velodyne
    return gt


def test_metric_definitions_on_known_ratios():
    gt = np.array([2.0, 4.0, 10.0])
    perfect = compute_depth_errors(gt, gt)
    assert all(perfect[k] == 0.0 for k in ("abs_rel", "sq_rel", "rmse", "rmse_log"))
    assert perfect["a1"] == perfect["a2"] == perfect["a3"] == 1.0
    double = compute_depth_errors(gt, 2 * gt)
    assert double["abs_rel"] == pytest.approx(1.0)
    assert double["sq_rel"] == pytest.approx(np.mean(gt))
    assert double["rmse"] == pytest.approx(np.sqrt(np.mean(gt**2)))
    assert double["rmse_log"] == pytest.approx(np.log(2.0))
    assert double["a1"] == double["a2"] == double["a3"] == 0.0  # 2 > 1.25^3 = 1.953
    # Ratios 1.2, 1.5 and 1.9 fall under the 1st, 2nd and 3rd thresholds.
    m = compute_depth_errors(gt, gt * np.array([1.2, 1.5, 1.9]))
    assert (m["a1"], m["a2"], m["a3"]) == pytest.approx((1 / 3, 2 / 3, 1.0))
    # The threshold is symmetric: under-estimating by the same ratio counts the same.
    assert compute_depth_errors(gt, gt / 1.5)["a2"] == 1.0


def test_median_scaling_removes_a_per_image_scale_and_can_be_switched_off():
    gts = [_gt(seed=0), _gt(seed=1)]
    preds = [g * 3.0 for g in gts[:1]] + [g * 0.2 for g in gts[1:]]
    preds = [np.where(g > 0, p, 7.0) for g, p in zip(gts, preds)]  # any value where gt is empty
    r = evaluate_depth(gts, preds, pred_is_depth=True)
    assert r["abs_rel"] == pytest.approx(0.0, abs=1e-6) and r["a1"] == 1.0 and r["n"] == 2 and r["cap"] == 80.0
    r = evaluate_depth(gts[:1], preds[:1], pred_is_depth=True, median_scaling=False)
    g = gts[0][garg_crop_mask(gts[0].shape) & (gts[0] > 1e-3) & (gts[0] < 80)].astype(np.float64)
    assert r["abs_rel"] == pytest.approx(np.mean(np.abs(g - np.minimum(3 * g, 80.0)) / g))  # clamped at the cap
    assert r["abs_rel"] > 1.0


def test_disparity_is_resized_bilinearly_then_inverted():
    gt = np.full((20, 40), 10.0, dtype=np.float32)
    disp = np.full((5, 10), 0.05, dtype=np.float32)  # depth 20 at quarter size
    depth = prediction_to_depth(disp, gt.shape)
    assert depth.shape == (20, 40) and np.allclose(depth, 20.0)
    r = evaluate_depth([gt], [disp], garg_crop=False, median_scaling=False)
    assert r["abs_rel"] == pytest.approx(1.0) and r["rmse"] == pytest.approx(10.0)
    # A ramp in disparity: resizing the disparity (then inverting) is not resizing the depth.
    ramp = np.linspace(0.02, 0.5, 10, dtype=np.float32)[None].repeat(5, 0)
    from_disp = prediction_to_depth(ramp, gt.shape)
    from_depth = prediction_to_depth(1.0 / ramp, gt.shape, pred_is_depth=True)
    assert not np.allclose(from_disp, from_depth)
    import cv2

    np.testing.assert_allclose(from_disp, 1.0 / cv2.resize(ramp, (40, 20), interpolation=cv2.INTER_LINEAR))


def test_garg_crop_bounds_and_effect():
    mask = garg_crop_mask((375, 1242))
    rows, cols = np.nonzero(mask)
    assert (rows.min(), rows.max(), cols.min(), cols.max()) == (153, 370, 44, 1196)
    gt = np.full((375, 1242), 10.0, dtype=np.float32)
    pred = gt.copy()
    pred[:153] = 30.0  # wrong only above the crop
    assert evaluate_depth([gt], [pred], pred_is_depth=True, median_scaling=False)["abs_rel"] == 0.0
    off = evaluate_depth([gt], [pred], pred_is_depth=True, median_scaling=False, garg_crop=False)
    assert off["abs_rel"] == pytest.approx(2.0 * 153 / 375)


def test_cap_masks_the_ground_truth_and_clamps_the_prediction():
    gt = np.full((10, 10), 40.0, dtype=np.float32)
    gt[:, :5] = 60.0  # beyond the 50 m cap: not evaluated at cap 50
    pred = np.full((10, 10), 40.0, dtype=np.float32)
    pred[0, 5:] = 100.0  # clamped to 50 at cap 50, to 80 at cap 80
    kw = dict(pred_is_depth=True, median_scaling=False, garg_crop=False)
    r50 = evaluate_depth([gt], [pred], max_depth=50, **kw)
    assert r50["abs_rel"] == pytest.approx(0.1 * 10 / 40) and r50["cap"] == 50.0
    r80 = evaluate_depth([gt], [pred], max_depth=80, **kw)
    # all 100 pixels: 50 at 60 m predicted 40 (error 1/3), 5 at 40 m predicted 80 (error 1)
    assert r80["abs_rel"] == pytest.approx((50 * (20 / 60) + 5 * 1.0) / 100)


def test_metrics_are_averaged_over_images_not_pooled_over_pixels():
    small = np.zeros((10, 10), dtype=np.float32)
    small[0, 0] = 10.0
    big = np.full((10, 10), 10.0, dtype=np.float32)
    kw = dict(pred_is_depth=True, median_scaling=False, garg_crop=False, return_per_image=True)
    r = evaluate_depth([small, big], [np.full((10, 10), 12.0), np.full((10, 10), 10.0)], **kw)
    assert r["abs_rel"] == pytest.approx((0.2 + 0.0) / 2)
    np.testing.assert_allclose(r["per_image"]["abs_rel"], [0.2, 0.0])
    assert set(DEPTH_METRIC_KEYS) <= set(r)


def test_user_errors():
    gt = np.full((4, 4), 5.0)
    with pytest.raises(SavoError, match="2 predictions for 1"):
        evaluate_depth([gt], [gt, gt])
    with pytest.raises(SavoError, match="valid"):
        evaluate_depth([np.zeros((4, 4))], [gt], garg_crop=False)


def test_load_predictions(tmp_path):
    good = tmp_path / "disp.npy"
    np.save(good, np.ones((3, 1, 8, 16), dtype=np.float32))
    preds = load_predictions(good)
    assert len(preds) == 3 and preds[0].shape == (8, 16)
    bad = tmp_path / "nan.npy"
    arr = np.ones((3, 8, 16), dtype=np.float32)
    arr[2, 1, 1] = np.nan
    np.save(bad, arr)
    with pytest.raises(DataError, match=r"nan\.npy.*prediction 2"):
        load_predictions(bad)
    np.save(bad, np.ones((8, 16)))
    with pytest.raises(DataError, match="nan.npy"):
        load_predictions(bad)
