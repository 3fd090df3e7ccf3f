"""inverse_warp on real KITTI odometry data: stereo depth + ground-truth pose must explain motion.

Sequence 06, frames t = 0, 2, ..., 18: depth of frame t from OpenCV SGBM on the
image_0/image_1 pair (half resolution), ground-truth ``T_{t+1}_t = inv(pose[t+1]) @
pose[t]``; warping frame t+1 into frame t must cut the mean absolute grey error on the
valid pixels to well under half of leaving frame t+1 unwarped. The reversed convention
makes the error worse than no warp at all, so this also pins down the pose convention.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from savo.geometry import inverse_warp, relative_pose, resize_intrinsics
from savo.io.kitti import read_grey, read_odometry_calib
from savo.io.poses import read_kitti_poses

FRAMES = range(0, 20, 2)
MIN_DEPTH, MAX_DEPTH = 1.0, 80.0


def _stereo_depth(left: np.ndarray, right: np.ndarray, fx: float, baseline: float) -> np.ndarray:
    block = 5
    sgbm = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=64,
        blockSize=block,
        P1=8 * block * block,
        P2=32 * block * block,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
    )
    disparity = sgbm.compute(left, right).astype(np.float32) / 16.0  # SGBM returns 16x fixed point
    depth = np.zeros_like(disparity)
    ok = disparity > 0.5
    depth[ok] = fx * baseline / disparity[ok]
    depth[(depth < MIN_DEPTH) | (depth > MAX_DEPTH)] = 0.0
    return depth


def _half(img: np.ndarray) -> np.ndarray:
    h, w = img.shape
    return cv2.resize(img, (w // 2, h // 2), interpolation=cv2.INTER_AREA)


def _warp_error_ratios(kitti_data, pose_convention: str) -> list[float]:
    seq = kitti_data / "kitti_odometry" / "sequences" / "06"
    calib = read_odometry_calib(seq / "calib.txt")
    P0, P1 = calib["P0"], calib["P1"]
    baseline = -P1[0, 3] / P1[0, 0]
    assert abs(baseline - 0.537) < 0.01
    poses = torch.from_numpy(read_kitti_poses(kitti_data / "kitti_odometry" / "poses" / "06.txt"))
    full_hw = read_grey(seq / "image_0" / "000000.png").shape
    half_hw = (full_hw[0] // 2, full_hw[1] // 2)
    K = resize_intrinsics(P0[:, :3], full_hw, half_hw)

    def as_t(a):
        return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))

    ratios = []
    for t in FRAMES:
        target = _half(read_grey(seq / "image_0" / f"{t:06d}.png"))
        right = _half(read_grey(seq / "image_1" / f"{t:06d}.png"))
        source = _half(read_grey(seq / "image_0" / f"{t + 1:06d}.png"))
        depth = _stereo_depth(target, right, K[0, 0], baseline)
        if pose_convention == "inv(pose[s]) @ pose[t]":
            T = relative_pose(poses[t + 1], poses[t])
        else:
            T = relative_pose(poses[t], poses[t + 1])
        warped, valid = inverse_warp(
            as_t(source)[None, None] / 255.0, as_t(depth)[None, None], as_t(T)[None], as_t(K)[None]
        )
        mask = (valid[0, 0].numpy() > 0) & (depth > 0)
        assert mask.mean() > 0.4, f"frame {t}: only {mask.mean():.0%} of the pixels are usable"
        tgt = target.astype(np.float32) / 255.0
        err_warped = np.abs(warped[0, 0].numpy() - tgt)[mask].mean()
        err_unwarped = np.abs(source.astype(np.float32) / 255.0 - tgt)[mask].mean()
        ratios.append(float(err_warped / err_unwarped))
    return ratios


def test_gt_pose_and_stereo_depth_warp_explains_the_motion(kitti_data):
    ratios = _warp_error_ratios(kitti_data, "inv(pose[s]) @ pose[t]")
    mean_ratio = float(np.mean(ratios))
    print(f"\nKITTI 06 warp error / unwarped error, frames {list(FRAMES)}: mean {mean_ratio:.3f}, "
          f"per frame {np.round(ratios, 3).tolist()}")
    assert mean_ratio < 0.5
    assert max(ratios) < 0.6


def test_reversed_pose_convention_does_not_explain_the_motion(kitti_data):
    ratios = _warp_error_ratios(kitti_data, "reversed")
    assert float(np.mean(ratios)) > 0.8
