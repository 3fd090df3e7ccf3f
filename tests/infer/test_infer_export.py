"""``savo export``: ONNX (onnxruntime) and TorchScript graphs give PyTorch's outputs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import savo
from infer_fixtures import scene_frames
from savo.cli.main import main

ATOL = 1e-4


def _stream_through_step_graph(run, engine, frames, info):
    """Drive an exported step graph like Odometry does; returns (depths, trajectory)."""
    from savo.data.flow import to_grey

    graph = info["graphs"][0]
    names = list(graph["inputs"])
    m = info["model"]
    h, w = info["image_size"]
    state = {
        "h_in": np.zeros((m["lstm_layers"], 1, m["lstm_hidden"]), np.float32),
        "c_in": np.zeros((m["lstm_layers"], 1, m["lstm_hidden"]), np.float32),
        "prev_depth": np.ones((1, 1, h, w), np.float32),
        "prev_code": np.zeros((1, m["code_dim"]), np.float32),
    }
    prev_grey = None
    pose = np.eye(4)
    depths, poses = [], []
    for f in frames:
        small = engine.prepare(f)
        grey = to_grey(small)
        image = (small.transpose(2, 0, 1)[None] / 255.0).astype(np.float32)
        flow = engine.flow_tensor(prev_grey, grey)
        feeds = {
            "image": image,
            "flow": np.zeros((1, 2, h, w), np.float32) if flow is None else flow.numpy(),
            "prev_image": state.get("prev_image", image),
            **state,
        }
        out = run({k: feeds[k] for k in names})
        if prev_grey is not None:
            pose = pose @ out["T"][0].astype(np.float64)
        poses.append(pose)
        depths.append(out["depth"][0, 0])
        state.update(prev_image=image, prev_depth=out["depth"])
        if "code" in out:
            state["prev_code"] = out["code"]
        if "h_out" in out:
            state.update(h_in=out["h_out"], c_in=out["c_out"])
        prev_grey = grey
    return np.stack(depths), np.stack(poses)


@pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
def test_step_graph_reproduces_the_online_engine(tiny_ckpt, tmp_path, fmt, capsys):
    from savo.infer.export import run_onnx, run_torchscript

    out = tmp_path / ("vo.onnx" if fmt == "onnx" else "vo.pt")
    # The CLI's own check (batch 2, fresh inputs) runs for ONNX; TorchScript is checked below only.
    extra = [] if fmt == "onnx" else ["--no-verify"]
    assert main(["export", "--checkpoint", str(tiny_ckpt), "--format", fmt, "--out", str(out), *extra]) == 0
    printed = capsys.readouterr().out
    assert ("max |diff| vs torch" in printed) == (fmt == "onnx")
    info = json.loads(out.with_suffix(".json").read_text())
    graph = info["graphs"][0]
    assert graph["file"] == out.name
    assert list(graph["inputs"]) == ["image", "flow", "h_in", "c_in", "prev_image", "prev_depth", "prev_code"]
    assert list(graph["outputs"]) == ["disp", "depth", "code", "h_out", "c_out", "pose_vec", "T"]
    assert graph["inputs"]["h_in"] == [1, "B", 16] and graph["outputs"]["T"] == ["B", 4, 4]
    if fmt == "onnx":
        assert graph["max_abs_diff"] < ATOL

    if fmt == "onnx":
        run = lambda feeds: run_onnx(out, feeds)  # noqa: E731
    else:
        names = list(graph["outputs"])
        run = lambda feeds: run_torchscript(out, {k: torch.from_numpy(v) for k, v in feeds.items()}, names)  # noqa: E731
    frames = scene_frames(4)
    engine = savo.Odometry.from_checkpoint(tiny_ckpt)
    depths, traj = _stream_through_step_graph(run, engine, frames, info)
    ref = np.stack([engine.step(f)[0] for f in frames])
    np.testing.assert_allclose(depths, ref, atol=ATOL, rtol=1e-4)
    np.testing.assert_allclose(traj, engine.trajectory, atol=ATOL)


@pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
def test_per_network_graphs_match_torch(tiny_ckpt, tmp_path, fmt):
    from savo.infer.export import build_graphs, export_model, run_onnx, run_torchscript
    from savo.train.checkpoint import load_model

    suffix = ".onnx" if fmt == "onnx" else ".pt"
    info = export_model(tiny_ckpt, tmp_path / f"net{suffix}", fmt, per_network=True, verify=False)
    files = {g["graph"]: g["file"] for g in info["graphs"]}
    assert files == {"flow_lstm": f"net.flow_lstm{suffix}", "depth": f"net.depth{suffix}", "pose": f"net.pose{suffix}"}
    model, _ = load_model(tiny_ckpt)
    # Fresh inputs with batch 3 (the batch axis is dynamic) and real codes/depths of the model.
    for spec in build_graphs(model, 64, 96, per_network=True, batch=3, seed=5):
        with torch.inference_mode():
            ref = spec.module(*spec.inputs.values())
        ref = ref if isinstance(ref, tuple) else (ref,)
        path = tmp_path / files[spec.name]
        if fmt == "onnx":
            got = run_onnx(path, {k: v.numpy() for k, v in spec.inputs.items()})
        else:
            got = run_torchscript(path, spec.inputs, spec.outputs)
        assert list(got) == spec.outputs
        for name, r in zip(spec.outputs, ref):
            np.testing.assert_allclose(got[name], r.numpy(), atol=ATOL, err_msg=f"{spec.name}.{name}")
    assert info["graphs"][1]["inputs"] == {"image": ["B", 3, 64, 96], "code": ["B", 16]}
    assert list(info["graphs"][2]["inputs"]) == ["image_a", "depth_a", "image_b", "depth_b", "code_a", "code_b", "flow"]
    # The recipe for the flow input names the method the checkpoint was trained with (the CPU preset's DIS).
    assert info["preprocessing"]["flow"].startswith("cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).calc(")


def test_baseline_export_has_no_code_inputs(baseline_ckpt, tmp_path):
    from savo.infer.export import export_model

    info = export_model(baseline_ckpt, tmp_path / "base.onnx", "onnx")
    graph = info["graphs"][0]
    assert list(graph["inputs"]) == ["image", "prev_image", "prev_depth"]
    assert list(graph["outputs"]) == ["disp", "depth", "pose_vec", "T"]
    assert graph["max_abs_diff"] < ATOL


def test_export_errors(tiny_ckpt, tmp_path, capsys):
    assert main(["export", "--checkpoint", str(tmp_path / "x.pt"), "--format", "onnx", "--out", str(tmp_path / "a.onnx")]) == 2
    assert "no such checkpoint" in capsys.readouterr().err
    assert main(["export", "--checkpoint", str(tiny_ckpt), "--format", "onnx", "--out", str(tmp_path)]) == 2
    assert "not a folder" in capsys.readouterr().err
