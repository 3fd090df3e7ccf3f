"""Depth for evaluation: each Eigen test image is the last frame of a training-like clip."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

import savo
from infer_fixtures import scene_frames, write_folder
from savo.errors import DataError

DRIVE = "2011_09_26/2011_09_26_drive_0001_sync"


@pytest.fixture(scope="module")
def raw_root(tmp_path_factory):
    """A KITTI-raw-shaped folder: one drive, 10 frames of camera 02."""
    root = tmp_path_factory.mktemp("kitti_raw")
    names = [f"{i:010d}.png" for i in range(10)]
    write_folder(root / DRIVE / "image_02" / "data", scene_frames(10, shift=4, seed=3), names)
    return root


def _reference(ckpt, folder, first, length, with_predecessor):
    """(disparity, refined code) of the last frame of the training clip first..first+length-1."""
    from savo.data.folder import ImageFolderDataset
    from savo.train.checkpoint import load_model

    model, cfg = load_model(ckpt)
    data = dataclasses.replace(cfg.data, kind="folder", root=str(folder), fx=100.0, augment=False, seq_len=length)
    ds = ImageFolderDataset(data, "train", require_predecessor=with_predecessor)
    index = next(i for i in range(len(ds)) if ds.clip(i)[1][0] == first)
    assert (ds.clip(index)[2] is not None) == with_predecessor
    item = ds[index]
    with torch.inference_mode():
        out = model(item["images"][None], item["flows"][None])
    return out.disp[0][0, -1, 0].numpy(), out.refined_codes[0, -1].numpy()


def test_context_clip_of_a_test_image(raw_root):
    from savo.infer.evaluation import context_clip

    folder = raw_root / DRIVE / "image_02" / "data"
    paths = lambda ids: [folder / f"{i:010d}.png" for i in ids]  # noqa: E731
    # seq_len 5: frames 4..8, and frame 3 for the first flow.
    assert context_clip(folder / "0000000008.png", 5) == (paths(range(3, 9)), True)
    assert context_clip(folder / "0000000005.png", 5) == (paths(range(0, 6)), True)
    # Near the drive start: as many frames as exist, no predecessor (first flow zeros).
    assert context_clip(folder / "0000000002.png", 5) == (paths(range(0, 3)), False)
    assert context_clip(folder / "0000000009.png", 3, frame_step=2) == (paths([3, 5, 7, 9]), True)
    assert context_clip(folder / "0000000008.png", 1) == (paths([7, 8]), True)


def test_clip_disparity_is_the_training_forward(tiny_ckpt, raw_root):
    from savo.infer.evaluation import clip_disparity, context_clip

    engine = savo.Odometry.from_checkpoint(tiny_ckpt)
    folder = raw_root / DRIVE / "image_02" / "data"
    for target, first, length, with_prev in ((8, 4, 5, True), (2, 0, 3, False)):
        chain, has_prev = context_clip(folder / f"{target:010d}.png", 5)
        disp, code = clip_disparity(engine, chain, has_prev, return_code=True)
        ref_disp, ref_code = _reference(tiny_ckpt, folder, first, length, with_prev)
        np.testing.assert_allclose(disp, ref_disp, rtol=1e-4)
        np.testing.assert_allclose(code, ref_code, rtol=1e-4, atol=1e-5)
    # The context matters: frame 8 alone (zero flow, zero state) gives another code.
    chain, has_prev = context_clip(folder / "0000000008.png", 5)
    _, with_context = clip_disparity(engine, chain, has_prev, return_code=True)
    _, alone = clip_disparity(engine, chain[-1:], False, return_code=True)
    assert np.abs(alone - with_context).max() > 1e-3


def test_split_depths_follow_the_split_file(tiny_ckpt, raw_root, tmp_path):
    from savo.infer.evaluation import clip_disparity, context_clip, predict_split_depths

    split = tmp_path / "test_files.txt"
    split.write_text(f"{DRIVE} 0000000008 l\n{DRIVE} 0000000002 l\n{DRIVE} 0000000005 l\n")
    disps = predict_split_depths(tiny_ckpt, raw_root, str(split), progress=False)
    assert disps.shape == (3, 64, 96) and disps.dtype == np.float32
    engine = savo.Odometry.from_checkpoint(tiny_ckpt)
    folder = raw_root / DRIVE / "image_02" / "data"
    for disp, frame in zip(disps, (8, 2, 5)):
        chain, has_prev = context_clip(folder / f"{frame:010d}.png", 5)
        np.testing.assert_allclose(disp, clip_disparity(engine, chain, has_prev), rtol=1e-5)


def test_split_depths_name_missing_images(tiny_ckpt, raw_root, tmp_path):
    from savo.infer.evaluation import predict_split_depths

    split = tmp_path / "test_files.txt"
    split.write_text(f"{DRIVE} 0000000008 l\n{DRIVE} 0000000042 l\n{DRIVE} 0000000003 r\n")
    with pytest.raises(DataError, match=r"2 of 3 test images are missing: .*0000000042\.png.*image_03/data/0000000003\.png"):
        predict_split_depths(tiny_ckpt, raw_root, str(split), progress=False)


def test_predict_sequence_is_the_online_engine(tiny_ckpt, raw_root):
    from savo.infer.evaluation import predict_sequence

    folder = raw_root / DRIVE / "image_02" / "data"
    disps, traj = predict_sequence(tiny_ckpt, folder)
    assert disps.shape == (10, 64, 96) and traj.shape == (10, 4, 4)
    vo = savo.Odometry.from_checkpoint(tiny_ckpt)
    frames = scene_frames(10, shift=4, seed=3)
    ref = [vo.process(f).disp for f in frames]
    np.testing.assert_allclose(disps, np.stack(ref), rtol=1e-5)
    np.testing.assert_allclose(traj, vo.trajectory, atol=1e-9)
    # Arrays in, an existing engine: the same (the engine is reset first).
    disps2, traj2 = predict_sequence(vo, frames[:4])
    np.testing.assert_allclose(disps2, disps[:4], rtol=1e-5)
    np.testing.assert_allclose(traj2, traj[:4], atol=1e-9)


def test_clip_disparity_of_the_single_view_baseline(baseline_ckpt, raw_root):
    """Without codes the context cannot matter: the disparity is DepthNet's on the image alone."""
    from savo.infer.evaluation import clip_disparity, context_clip
    from savo.io.kitti import read_image

    engine = savo.Odometry.from_checkpoint(baseline_ckpt)
    folder = raw_root / DRIVE / "image_02" / "data"
    chain, has_prev = context_clip(folder / "0000000008.png", 5)
    disp = clip_disparity(engine, chain, has_prev)
    np.testing.assert_allclose(disp, engine.process(read_image(chain[-1])).disp, rtol=1e-5)
