"""Export the per-frame networks of a checkpoint to ONNX or TorchScript (``savo export``).

Graphs (``B`` is dynamic in ONNX; TorchScript traces are shape-generic in B as well;
``H x W`` is the training size ``cfg.data.height x cfg.data.width`` and is fixed; ``D`` =
``model.code_dim``, ``NL`` = ``model.lstm_layers``, ``NH`` = ``model.lstm_hidden``).
All tensors float32. Inputs/outputs in brackets exist only when the model has that part
(``use_code``, ``use_lstm``, ``pose_uses_code``; ``flow`` also with ``pose_uses_flow``).

``step`` (the default, one file): one whole online step with explicit state.

====================  =================  ====================================================
input                 shape              meaning
====================  =================  ====================================================
``image``             (B, 3, H, W)       new frame, RGB in [0, 1]
[``flow``]            (B, 2, H, W)       optical flow F(prev, new) / (W, H); zeros at frame 0
[``h_in``, ``c_in``]  (NL, B, NH)        CodeLSTM state; zeros at frame 0
``prev_image``        (B, 3, H, W)       previous frame (any image at frame 0)
``prev_depth``        (B, 1, H, W)       previous ``depth`` output (ones at frame 0)
[``prev_code``]       (B, D)             previous ``code`` output (zeros at frame 0)
====================  =================  ====================================================

outputs: ``disp``, ``depth`` (B, 1, H, W) (finest scale); [``code``] (B, D) refined code;
[``h_out``, ``c_out``] (NL, B, NH); ``pose_vec`` (B, 6) ``[rx, ry, rz, tx, ty, tz]`` and
``T`` (B, 4, 4) of ``T_prev_new`` (points of the new frame -> previous frame; ignore them
at frame 0). Feed ``depth``, ``code``, ``h_out``, ``c_out`` and ``image`` back as the
next step's ``prev_depth``, ``prev_code``, ``h_in``, ``c_in`` and ``prev_image``, and
accumulate ``pose[t] = pose[t-1] @ T``.

``--per-network`` writes three files instead (``OUT`` = ``name.ext``):

- ``name.flow_lstm.ext`` (only with codes): ``flow`` [, ``h_in``, ``c_in``] -> ``code``
  [, ``h_out``, ``c_out``] (FlowEncoder + one CodeLSTM step);
- ``name.depth.ext``: ``image`` [, ``code``] -> ``disp``, ``depth`` (DepthNet);
- ``name.pose.ext``: ``image_a``, ``depth_a``, ``image_b``, ``depth_b`` [, ``code_a``,
  ``code_b``] [, ``flow``] -> ``pose_vec``, ``T`` of ``T_a_b`` (a = previous, b = new;
  PoseMaskNet pose head, no mask decoder; ``flow`` = F(a, b) / (W, H) with ``pose_uses_flow``).

Beside every export a ``name.json`` lists the graphs with their input/output names and
shapes, the image size and the pre-processing (so a deployment needs no savo code).
Files are written atomically. ONNX export uses PyTorch's TorchScript-based exporter
(``dynamo=False``: it needs no extra package) at ``opset`` (default 17).
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from savo.checkpoint_io import load_model
from savo.data.flow import DISParams, flow_params_for
from savo.errors import SavoError
from savo.utils.atomic import atomic_write_bytes, atomic_write_json

__all__ = ["export_model", "build_graphs", "GraphSpec", "FORMATS", "run_onnx", "run_torchscript"]

FORMATS = ("onnx", "torchscript")
_SUFFIX = {"onnx": ".onnx", "torchscript": ".pt"}


@dataclass
class GraphSpec:
    """One exportable graph: a module, its named example inputs and output names."""

    name: str
    module: nn.Module
    inputs: dict[str, torch.Tensor]
    outputs: list[str]
    batch_axes: dict[str, int] = field(default_factory=dict)  # tensor name -> its batch axis

    def shapes(self) -> dict[str, dict[str, list]]:
        """Input/output shapes with the batch axis written ``"B"``."""
        def sym(name: str, t: torch.Tensor) -> list:
            shape: list[Any] = list(t.shape)
            shape[self.batch_axes.get(name, 0)] = "B"
            return shape

        with torch.inference_mode():
            outs = self.module(*self.inputs.values())
        outs = outs if isinstance(outs, tuple) else (outs,)
        return {
            "inputs": {k: sym(k, v) for k, v in self.inputs.items()},
            "outputs": {k: sym(k, v) for k, v in zip(self.outputs, outs)},
        }


class _FlowLSTM(nn.Module):
    def __init__(self, model: nn.Module):
        super().__init__()
        self.flow_encoder = model.flow_encoder
        self.code_lstm = model.code_lstm

    def forward(self, flow: torch.Tensor, *state: torch.Tensor):
        code = self.flow_encoder(flow)
        if self.code_lstm is None:
            return code
        code, (h, c) = self.code_lstm.step(code, (state[0], state[1]))
        return code, h, c


class _Depth(nn.Module):
    def __init__(self, model: nn.Module):
        super().__init__()
        self.depth_net = model.depth_net

    def forward(self, image: torch.Tensor, *extra: torch.Tensor):
        disps, depths = self.depth_net(image, extra[0] if extra else None)
        return disps[0], depths[0]


class _Pose(nn.Module):
    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, image_a, depth_a, image_b, depth_b, *extra):
        extra = list(extra)
        flow = extra.pop() if self.model.pose_uses_flow else None
        a, b = (extra[0], extra[1]) if extra else (None, None)
        return self.model.relative_pose(image_a, depth_a, image_b, depth_b, a, b, flow)


class _Step(nn.Module):
    """image [, flow] [, h_in, c_in], prev_image, prev_depth [, prev_code] -> see module docstring."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model
        self.use_code = model.flow_encoder is not None
        self.use_flow = model.needs_flow
        self.use_lstm = model.code_lstm is not None
        self.pose_code = model.pose_net.code_dim is not None

    def forward(self, *args: torch.Tensor):
        args = list(args)
        image = args.pop(0)
        flow = args.pop(0) if self.use_flow else None
        state = (args.pop(0), args.pop(0)) if self.use_lstm else None
        prev_image, prev_depth = args.pop(0), args.pop(0)
        prev_code = args.pop(0) if self.pose_code else None
        disps, depths, code, state = self.model.encode_frame(image, flow, state)
        pose_vec, T = self.model.relative_pose(prev_image, prev_depth, image, depths[0], prev_code, code, flow)
        out = [disps[0], depths[0]]
        if self.use_code:
            out.append(code)
        if self.use_lstm:
            out.extend(state)
        return tuple(out + [pose_vec, T])


def _example_inputs(model: nn.Module, height: int, width: int, batch: int, seed: int) -> dict[str, torch.Tensor]:
    """Plausible tensors (real depths and codes of the model) to trace and to verify with."""
    g = torch.Generator().manual_seed(seed)
    device = next(model.parameters()).device
    ex: dict[str, torch.Tensor] = {
        "image": torch.rand(batch, 3, height, width, generator=g),
        "prev_image": torch.rand(batch, 3, height, width, generator=g),
        "flow": 0.02 * torch.randn(batch, 2, height, width, generator=g),
    }
    if model.code_lstm is not None:
        layers, hidden = model.code_lstm.num_layers, model.code_lstm.hidden
        ex["h_in"] = 0.1 * torch.randn(layers, batch, hidden, generator=g)
        ex["c_in"] = 0.1 * torch.randn(layers, batch, hidden, generator=g)
    ex = {k: v.to(device) for k, v in ex.items()}
    with torch.inference_mode():
        state = (ex["h_in"], ex["c_in"]) if "h_in" in ex else None
        flow = ex["flow"] if model.flow_encoder is not None else None
        _, depths, code, _ = model.encode_frame(ex["prev_image"], flow, state)
    ex["prev_depth"] = depths[0].clone()
    if code is not None:
        ex["prev_code"] = code.clone()
        ex["code"] = code.clone()
    return ex


def build_graphs(model: nn.Module, height: int, width: int, per_network: bool, batch: int = 1, seed: int = 0) -> list[GraphSpec]:
    """The graphs to export for ``model`` (a SequenceModel in eval mode), with example inputs."""
    ex = _example_inputs(model, height, width, batch, seed)
    use_code = model.flow_encoder is not None
    use_lstm = model.code_lstm is not None
    pose_code = model.pose_net.code_dim is not None
    state_axes = {"h_in": 1, "c_in": 1, "h_out": 1, "c_out": 1}
    graphs = []
    if not per_network:
        names = ["image"] + (["flow"] if model.needs_flow else []) + (["h_in", "c_in"] if use_lstm else [])
        names += ["prev_image", "prev_depth"] + (["prev_code"] if pose_code else [])
        outs = ["disp", "depth"] + (["code"] if use_code else []) + (["h_out", "c_out"] if use_lstm else [])
        graphs.append(GraphSpec("step", _Step(model).eval(), {n: ex[n] for n in names}, outs + ["pose_vec", "T"], state_axes))
        return graphs
    if use_code:
        inputs = {"flow": ex["flow"]}
        outs = ["code"]
        if use_lstm:
            inputs.update(h_in=ex["h_in"], c_in=ex["c_in"])
            outs += ["h_out", "c_out"]
        graphs.append(GraphSpec("flow_lstm", _FlowLSTM(model).eval(), inputs, outs, state_axes))
    inputs = {"image": ex["image"]}
    if use_code:
        inputs["code"] = ex["code"]
    graphs.append(GraphSpec("depth", _Depth(model).eval(), inputs, ["disp", "depth"]))
    inputs = {"image_a": ex["prev_image"], "depth_a": ex["prev_depth"], "image_b": ex["image"], "depth_b": ex["prev_depth"].flip(-1)}
    if pose_code:
        inputs.update(code_a=ex["prev_code"], code_b=ex["code"].flip(0) if batch > 1 else 0.9 * ex["code"])
    if model.pose_uses_flow:
        inputs["flow"] = ex["flow"]
    graphs.append(GraphSpec("pose", _Pose(model).eval(), inputs, ["pose_vec", "T"]))
    return graphs


def _quiet():
    ctx = warnings.catch_warnings()
    ctx.__enter__()
    warnings.simplefilter("ignore")  # tracer / deprecation chatter of the legacy exporters
    return ctx


def _export_one(spec: GraphSpec, fmt: str, opset: int) -> bytes:
    buf = io.BytesIO()
    args = tuple(spec.inputs.values())
    ctx = _quiet()
    try:
        if fmt == "onnx":
            dynamic = {n: {spec.batch_axes.get(n, 0): "B"} for n in list(spec.inputs) + spec.outputs}
            torch.onnx.export(
                spec.module,
                args,
                buf,
                dynamo=False,
                opset_version=opset,
                input_names=list(spec.inputs),
                output_names=spec.outputs,
                dynamic_axes=dynamic,
                do_constant_folding=True,
            )
        else:
            with torch.no_grad():
                traced = torch.jit.trace(spec.module, args, check_trace=False)
            torch.jit.save(traced, buf)
    finally:
        ctx.__exit__(None, None, None)
    data = buf.getvalue()
    if fmt == "onnx":
        import onnx

        onnx.checker.check_model(onnx.load_from_string(data))
    return data


def run_onnx(path: str | Path, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Run an exported ONNX graph with onnxruntime (CPU) on named numpy inputs."""
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    names = [o.name for o in session.get_outputs()]
    return dict(zip(names, session.run(None, {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in inputs.items()})))


def run_torchscript(path: str | Path, inputs: dict[str, torch.Tensor], output_names: list[str]) -> dict[str, np.ndarray]:
    """Run an exported TorchScript graph on named inputs (in the graph's input order)."""
    module = torch.jit.load(str(path), map_location="cpu")
    # No profiling/fusion passes: a one-off run is several times faster without them.
    with torch.inference_mode(), torch.jit.optimized_execution(False):
        outs = module(*inputs.values())
    outs = outs if isinstance(outs, tuple) else (outs,)
    return {k: v.numpy() for k, v in zip(output_names, outs)}


def _verify(spec: GraphSpec, path: Path, fmt: str, model: nn.Module, height: int, width: int) -> float:
    """Max |exported - torch| over the outputs, on fresh inputs with batch 2 (checks the dynamic batch)."""
    fresh = {g.name: g for g in build_graphs(model, height, width, spec.name != "step", batch=2, seed=1)}[spec.name]
    with torch.inference_mode():
        ref = fresh.module(*fresh.inputs.values())
    ref = ref if isinstance(ref, tuple) else (ref,)
    if fmt == "onnx":
        got = run_onnx(path, {k: v.cpu().numpy() for k, v in fresh.inputs.items()})
    else:
        got = run_torchscript(path, {k: v.cpu() for k, v in fresh.inputs.items()}, spec.outputs)
    return max(float(np.abs(got[n] - r.cpu().numpy()).max()) for n, r in zip(spec.outputs, ref))


def export_model(
    checkpoint: str | Path,
    out: str | Path,
    fmt: str = "onnx",
    *,
    opset: int = 17,
    per_network: bool = False,
    verify: bool = True,
) -> dict[str, Any]:
    """Export a checkpoint's per-frame networks; returns the description written to ``name.json``.

    ``verify``: run each exported file (onnxruntime / torch.jit.load) on fresh inputs with
    batch 2 and record the largest absolute difference to PyTorch (``max_abs_diff``).
    """
    if fmt not in FORMATS:
        raise SavoError(f"unknown export format {fmt!r}; choose {' or '.join(FORMATS)}")
    if fmt == "onnx" and not 7 <= opset <= 21:
        raise SavoError(f"--opset must be between 7 and 21, got {opset}")
    out = Path(out)
    if out.is_dir():
        raise SavoError(f"{out}: --out must be a file name, not a folder")
    model, cfg = load_model(checkpoint, "cpu")
    model.eval()
    h, w = int(cfg.data.height), int(cfg.data.width)
    suffix = out.suffix or _SUFFIX[fmt]
    stem = out.with_suffix("") if out.suffix else out
    graphs = build_graphs(model, h, w, per_network)
    described = []
    for spec in graphs:
        path = Path(f"{stem}{suffix}") if not per_network else Path(f"{stem}.{spec.name}{suffix}")
        try:
            data = _export_one(spec, fmt, opset)
        except ImportError as e:
            raise SavoError(f"export to {fmt} needs the package {e.name!r} (pip install savo[export])") from None
        atomic_write_bytes(path, data)
        entry = {"graph": spec.name, "file": path.name, **spec.shapes()}
        if verify:
            try:
                entry["max_abs_diff"] = _verify(spec, path, fmt, model, h, w)
            except ImportError:
                entry["max_abs_diff"] = None
        described.append(entry)
    flow_params = flow_params_for(cfg.data.flow_method)
    if isinstance(flow_params, DISParams):
        flow_call = (
            f"cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_{flow_params.preset.upper()})"
            ".calc(prev_grey, new_grey, None)"
        )
    else:
        farneback_args = ", ".join(f"{v:g}" for v in flow_params.as_dict().values())
        flow_call = f"cv2.calcOpticalFlowFarneback(prev_grey, new_grey, None, {farneback_args})"
    info = {
        "format": fmt,
        "opset": opset if fmt == "onnx" else None,
        "checkpoint": str(checkpoint),
        "image_size": [h, w],
        "preprocessing": {
            "image": "RGB float32 in [0, 1], resized to image_size (area interpolation when shrinking)",
            "flow": f"{flow_call} on the "
            "uint8 grey versions of the resized frames, channels (u, v) divided by (W, H); zeros at frame 0",
            "state": "h_in/c_in zeros, prev_depth ones, prev_code zeros at frame 0",
        },
        "pose": "T = T_prev_new maps points of the new frame into the previous one; pose[t] = pose[t-1] @ T; "
        "pose_vec = [rx, ry, rz, tx, ty, tz], R = Rz Ry Rx; depth and translation share one unknown monocular scale",
        "model": {
            k: getattr(cfg.model, k)
            for k in ("use_code", "use_lstm", "pose_uses_code", "pose_uses_flow", "code_dim",
                      "lstm_hidden", "lstm_layers", "encoder_channels")
        },
        "graphs": described,
    }
    atomic_write_json(Path(f"{stem}.json"), info)
    return info
