"""Geometric targets for ``savo adapt``: the targets file and its clips (savo.data.targets), the
pull of the loss terms on a model trained with the renderer's exact depth and poses as targets
(a small A/B at equal steps), resume, and videos without geometry (savo.infer.geometric_targets)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

import two_view_scenes as world
from infer_fixtures import TINY, write_folder
from savo.config import load_config, save_config
from savo.data.targets import GeometricTargets, depth_weight, save_targets

N_FRAMES = 20  # the last 6 (one clip of 5 and its predecessor) are held out, 9 clips train
STEPS = 40
FACTOR = 100.0  # the targets file's metres per model unit


def _poses(n: int = N_FRAMES) -> np.ndarray:
    """Camera-to-world poses: 0.8 m forward a frame, turning 0.6 deg a frame (a car's motion)."""
    out, T = [], np.eye(4)
    for _ in range(n):
        out.append(T.copy())
        T = T @ world.pose(yaw_deg=0.6, z=0.8)
    return np.stack(out)


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> dict:
    """The ray-cast road-and-wall world: frames in a folder, K, and a targets file of its truth."""
    root = tmp_path_factory.mktemp("geo_targets")
    poses = _poses()
    frames = write_folder(root / "frames", [world.render(P) for P in poses])
    depth = np.stack([world.depth_of(P) for P in poses])[:, ::2, ::2]  # at half size, as the depth stage's
    weights = np.ones(N_FRAMES, np.float32)
    weights[0] = 0.0  # no step into the first frame
    path = root / "targets.npz"
    # In the network's units (as savo adapt gives them, data.geometry_targets_units=model): a fresh
    # CPU-preset network starts at depth 0.2 (model.depth_init), the world is 5-40 m.
    save_targets(path, poses, weights, np.log(depth), np.full(depth.shape, 0.05, np.float32), world.HW,
                 {"record": {"metres_per_model_unit": FACTOR}})
    return {"root": root, "frames": frames, "targets": path, "poses": poses}


def _cfg(scene: dict, out: Path, geo: float, extra=()):
    K = world.K
    return load_config(
        "cpu",
        TINY
        + [
            "data.kind=folder", f"data.root={scene['frames']}", f"data.fx={K[0, 0]}", f"data.cx={K[0, 2]}", f"data.cy={K[1, 2]}",
            f"data.geometry_targets={scene['targets']}", "data.num_workers=0", "data.flow_method=dis",
            f"loss.lambda_geo_depth={geo}", f"loss.lambda_geo_rot={geo}", f"loss.lambda_geo_trans={geo}",
            "train.val_every=0", "train.image_every=0", "train.ckpt_every=1000", "train.deterministic=true", "train.seed=0",
            "optim.batch_size=2", "train.amp=none",
        ]
        + list(extra),
    )


def _train(cfg, out: Path, steps: int, resume: bool = False):
    from savo.train.trainer import TrainOptions, train

    if not resume:
        save_config(cfg, out / "config.yaml")
    return train(TrainOptions(out=out, config=None if resume else out / "config.yaml", max_steps=steps, resume=resume,
                              progress=False))


def test_clips_carry_the_targets_through_the_augmentation(scene):
    from savo.data.factory import build_dataset

    cfg = _cfg(scene, scene["root"], 0.0, ["data.rotation_deg=5", "data.zoom_max=1.15"])
    ds = build_dataset(cfg, split="train")
    item = ds[3]
    L, H, W = cfg.data.seq_len, cfg.data.height, cfg.data.width
    assert item["depth_target"].shape == (L, 1, H, W) and item["depth_weight"].shape == (L, 1, H, W)
    assert item["pose_target"].shape == (L, 4, 4) and item["pose_weight"].shape == (L,)
    assert float(item["pose_weight"][0]) == 1.0  # clip 3 starts at frame 4: its step in is a target too
    has = item["depth_target"] > 0
    assert has.float().mean() > 0.8  # the world is measured everywhere; the rotation leaves empty corners
    assert torch.all(item["depth_weight"][has] == 1.0) and torch.all(item["depth_weight"][~has] == 0.0)
    # The augmentation's camera rotation turns the relative steps as it turns the camera: a step's
    # rotation angle and length stay those of the world (in model units), whatever the in-plane rotation.
    P = item["pose_target"].double()
    rel = torch.linalg.inv(P[:-1]) @ P[1:]
    angle = torch.rad2deg(torch.arccos(((rel[:, 0, 0] + rel[:, 1, 1] + rel[:, 2, 2] - 1) / 2).clamp(-1, 1)))
    assert torch.allclose(angle, torch.full_like(angle, 0.6), atol=1e-3)
    assert torch.allclose(rel[:, :3, 3].norm(dim=-1), torch.full((L - 1,), 0.8 / FACTOR, dtype=torch.float64), atol=1e-7)


def test_units_model_divides_depth_and_translation_by_the_files_factor(scene, tmp_path):
    t = GeometricTargets(scene["targets"])
    poses = t.poses
    path = tmp_path / "t.npz"
    save_targets(path, poses, t.pose_weight, t.log_depth.astype(np.float32), t.depth_sigma.astype(np.float32), t.native_hw,
                 {"record": {"metres_per_model_unit": 25.0}})
    from savo.data.augment import IDENTITY, plan_geometry

    plan = plan_geometry(world.K, world.HW, (64, 192), IDENTITY)
    metres = GeometricTargets(path, "metres").clip_item([1, 2], world.HW, plan, IDENTITY)
    model = GeometricTargets(path, "model").clip_item([1, 2], world.HW, plan, IDENTITY)
    on = metres["depth_target"] > 0
    assert torch.allclose(model["depth_target"][on] * 25.0, metres["depth_target"][on], rtol=2e-3)
    assert torch.allclose(model["pose_target"][:, :3, 3] * 25.0, metres["pose_target"][:, :3, 3], atol=1e-5)
    assert depth_weight(np.array([np.nan], np.float32)).tolist() == [0.0]


def test_targets_of_the_renderers_truth_pull_the_network_towards_them(scene, tmp_path):
    """A/B at equal steps, same seed, same clips: with the targets (all three weights 1) the
    network's held-out depth and steps come closer to the truth than with the paper's losses
    alone. Measured (2-core EPYC, 40 steps, deterministic): depth |log| 0.21 against 0.63,
    rotation 0.081 against 0.39 deg, relative translation 0.11 against 0.41; the bound (half the
    A arm's on each) leaves the B arm a margin of 1.4x to 2.5x, and fails if a term's pull is lost
    (the relative translation clamped at 1, which left it untaught, gave 0.58 against 0.41)."""
    from savo.checkpoint_io import load_model
    from savo.data.factory import build_dataset
    from savo.infer.adapt import geometry_agreement

    found = {}
    for name, geo in (("off", 0.0), ("on", 1.0)):
        out = tmp_path / name
        cfg = _cfg(scene, out, geo)
        _train(cfg, out, STEPS)
        model, _ = load_model(out / "checkpoints" / "last.pt", "cpu")
        val = build_dataset(cfg, split="val")
        assert val.held_out
        found[name] = geometry_agreement(model, cfg, val, "cpu")
        records = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
        assert all(math.isfinite(r["geo_depth"]) and r["geo_depth"] > 0 for r in records)  # logged in both arms
    on, off = found["on"], found["off"]
    assert on["depth_log_l1"] < 0.5 * off["depth_log_l1"], found
    assert on["trans"] < 0.5 * off["trans"], found
    assert on["rot_deg"] < 0.5 * off["rot_deg"], found


def test_resume_keeps_the_targets_and_their_weights(scene, tmp_path):
    from savo.train.checkpoint import load_checkpoint

    out = tmp_path / "run"
    _train(_cfg(scene, out, 0.5), out, 3)
    _train(None, out, 6, resume=True)
    state = load_checkpoint(out / "checkpoints" / "last.pt")
    assert state["step"] == 6
    assert state["config"]["loss"]["lambda_geo_depth"] == 0.5 and state["config"]["data"]["geometry_targets"] == str(scene["targets"])
    records = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records][-3:] == [4, 5, 6]
    assert all(r["geo_depth"] > 0 and r["geo_rot"] > 0 for r in records[-3:])


def test_a_video_without_geometry_adapts_with_the_papers_losses_and_says_so(tiny_ckpt, tmp_path, capsys):
    """No texture and no motion (a still grey ramp): the geometric stage takes no step itself; the adaptation runs with the paper's
    losses alone, with finite losses, and the summary and the output say why (--fast-flow: the preset flow throughout)."""
    from savo.cli.main import main
    from savo.infer.geometric_targets import MIN_CONFIDENT_STEPS

    ramp = np.repeat(np.linspace(60, 200, 90, dtype=np.float32)[:, None, None], 150, 1).repeat(3, 2).astype(np.uint8)
    blank = write_folder(tmp_path / "blank", [ramp.copy() for _ in range(20)])  # no texture, no motion
    out = tmp_path / "out"
    rc = main(["adapt", "--quiet", "--input", str(blank), "--out", str(out), "--fx", "100", "--checkpoint", str(tiny_ckpt),
               "--max-steps", "2", "data.num_workers=0", "train.val_every=0", "--no-colormap", "--no-plot", "--fast-flow"])
    stdout = capsys.readouterr().out
    assert rc == 0
    geo = json.loads((out / "summary.json").read_text())["adapt"]["geometry_targets"]
    assert geo["used"] is False and geo["confident_steps"] < MIN_CONFIDENT_STEPS and "paper's losses alone" in geo["reason"]
    assert geo["flow"] == "preset" and json.loads((out / "stream.json").read_text())["fine_flow"] is False  # --fast-flow
    assert geo["agreement"] is None and "geometric targets not used" in stdout
    cfg = (out / "config.yaml").read_text()
    assert "geometry_targets: null" in cfg and "lambda_geo_depth: 0.0" in cfg
    records = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert records and all(math.isfinite(r["total"]) for r in records)


def test_targets_are_reused_only_for_the_same_flow(scene, tiny_ckpt, tmp_path):
    """A second pass with the same input, checkpoint, intrinsics and flow reads the file; another
    flow (savo adapt's fine default against --fast-flow's preset) computes the targets again."""
    from savo.infer.geometric_targets import compute_targets

    path = tmp_path / "targets.npz"
    first, record = compute_targets(scene["frames"], path, tiny_ckpt, world.K, fine_flow=True)
    assert record["flow"] == "fine" and "cached" not in record and len(first) == N_FRAMES
    written = path.stat().st_mtime_ns
    _, again = compute_targets(scene["frames"], path, tiny_ckpt, world.K, fine_flow=True)
    assert again["cached"] is True and path.stat().st_mtime_ns == written
    _, preset = compute_targets(scene["frames"], path, tiny_ckpt, world.K, fine_flow=False)
    assert preset["flow"] == "preset" and "cached" not in preset
    assert GeometricTargets(path).meta["identity"]["flow"] == "preset"
