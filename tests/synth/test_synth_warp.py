"""Photometric consistency of the synthetic world: the GT depth and pose explain the motion.

Warping frame t+1 onto frame t with the exact depth of frame t and the exact relative pose
``T_{t+1}_t = inv(pose[t+1]) @ pose[t]`` must reproduce frame t far better than leaving
frame t+1 unwarped (errors on the pixels where the warp is valid and depth > 0). What is
left is occlusions, silhouettes and resampling: about 6-9x less error than unwarped at
128x416 (KITTI itself, with stereo depth, gives about 3x).
"""

from __future__ import annotations

import numpy as np
import torch

from savo.geometry import inverse_warp
from savo.io.kitti import read_depth_png, read_image
from savo.io.poses import read_kitti_poses
from savo.synth import render_world, synth_intrinsics


def _load(root, name):
    seq = root / "sequences" / name
    img = [torch.tensor(read_image(p)).permute(2, 0, 1)[None].double() / 255 for p in sorted((seq / "image_2").glob("*.png"))]
    depth = [torch.tensor(read_depth_png(p)).double()[None, None] for p in sorted((seq / "depth").glob("*.png"))]
    return img, depth, read_kitti_poses(root / "poses" / f"{name}.txt")


def _errors(target, source, depth, T, K):
    """Mean abs error of the warped and of the unwarped source on the valid pixels."""
    warped, valid = inverse_warp(source, depth, torch.tensor(T)[None], K)
    m = valid[0, 0] > 0
    assert m.float().mean() > 0.5
    return (warped - target).abs().mean(1)[0][m].mean().item(), (source - target).abs().mean(1)[0][m].mean().item()


def test_gt_depth_and_pose_warp_reproduces_the_frame(tmp_path):
    H, W = 128, 416  # the training resolution; at 64x192 edges dominate and the ratio is ~4
    world = render_world(tmp_path, sequences=2, frames=3, height=H, width=W, seed=0, progress=False)
    K = torch.tensor(synth_intrinsics(H, W))[None]
    ratios = []
    for name in world.sequences:
        img, depth, poses = _load(world.root, name)
        for t in range(len(img) - 1):
            T = np.linalg.inv(poses[t + 1]) @ poses[t]
            warped_err, unwarped_err = _errors(img[t], img[t + 1], depth[t], T, K)
            ratios.append(unwarped_err / warped_err)
            # The inverse transform (a convention mix-up) must not explain the motion.
            wrong_err, _ = _errors(img[t], img[t + 1], depth[t], np.linalg.inv(T), K)
            assert wrong_err > 3 * warped_err
    print("unwarped / warped photometric error:", np.round(ratios, 2))
    assert min(ratios) > 5.0
