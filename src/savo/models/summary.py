"""Parameters and compute of each network at the configured image size.

Compute is counted in MACs (multiply-accumulates; 1 MAC = 2 FLOPs) by forward hooks on
the layers that dominate it - Conv2d, ConvTranspose2d, Linear and LSTM - with the real
tensor shapes of one forward pass at ``data.height`` x ``data.width``. BatchNorm,
activations, pooling, resizing, warping and the losses are not counted (together they
are a few percent of the convolutions).

Per item: one frame for FlowEncoder/CodeLSTM/DepthNet, one frame pair for PoseMaskNet,
one image for the Discriminator. Per training clip of L = ``data.seq_len`` frames (the
forward passes of one training step, no backward): L frames through the flow encoder,
LSTM and DepthNet; L-1 consecutive pairs plus the trajectory-consistency pairs through
the pose part, L-1 pairs through the mask decoder; 4(L-1) discriminator images (real
and fake targets in the generator step and again in the discriminator step).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn

from savo.config import Config
from savo.models.sequence_model import SequenceModel, tc_pairs

__all__ = ["ModuleCost", "count_macs", "summarize", "format_summary"]


@dataclass
class ModuleCost:
    module: str
    params: int
    macs_per_item: int
    items_per_clip: int
    item: str

    @property
    def macs_per_clip(self) -> int:
        return self.macs_per_item * self.items_per_clip


def _layer_macs(module: nn.Module, inputs: tuple, output: Any) -> int:
    if isinstance(module, nn.Conv2d):
        kh, kw = module.kernel_size
        return output.numel() * (module.in_channels // module.groups) * kh * kw
    if isinstance(module, nn.ConvTranspose2d):
        kh, kw = module.kernel_size
        return inputs[0].numel() * (module.out_channels // module.groups) * kh * kw
    if isinstance(module, nn.Linear):
        return output.numel() * module.in_features
    if isinstance(module, nn.LSTM):
        x = inputs[0]
        steps = x.shape[0] * x.shape[1]  # batch x time (batch_first or not: the product is the same)
        macs = 0
        for layer in range(module.num_layers):
            in_size = module.input_size if layer == 0 else module.hidden_size
            macs += 4 * module.hidden_size * (in_size + module.hidden_size) * steps
        return macs
    return 0


def count_macs(root: nn.Module, run) -> dict[str, int]:
    """MACs per submodule name (relative to ``root``) of the leaf layers that ``run()`` executes."""
    counts: dict[str, int] = {}
    handles = []
    for name, module in root.named_modules():
        if isinstance(module, (nn.Conv2d, nn.ConvTranspose2d, nn.Linear, nn.LSTM)):

            def hook(mod, inp, out, name=name):
                counts[name] = counts.get(name, 0) + _layer_macs(mod, inp, out)

            handles.append(module.register_forward_hook(hook))
    try:
        with torch.no_grad():
            run()
    finally:
        for h in handles:
            h.remove()
    return counts


def _params(module: nn.Module, prefix: str | None = None, exclude: str | None = None) -> int:
    total = 0
    for name, p in module.named_parameters():
        if prefix is not None and not name.startswith(prefix):
            continue
        if exclude is not None and name.startswith(exclude):
            continue
        total += p.numel()
    return total


def summarize(cfg: Config) -> dict[str, Any]:
    """Measure every enabled module of ``cfg``'s model (random weights, eval mode, batch 1)."""
    model = SequenceModel.from_config(cfg).eval()
    m, d = cfg.model, cfg.data
    h, w, seq_len = d.height, d.width, d.seq_len
    image = torch.rand(1, 3, h, w)
    rows: list[ModuleCost] = []

    refined = None
    if model.flow_encoder is not None:
        flow = torch.zeros(1, 2, h, w)
        macs = count_macs(model.flow_encoder, lambda: model.flow_encoder(flow))
        rows.append(ModuleCost("FlowEncoder", _params(model.flow_encoder), sum(macs.values()), seq_len, "frame"))
        refined = torch.zeros(1, m.code_dim)
    if model.code_lstm is not None:
        macs = count_macs(model.code_lstm, lambda: model.code_lstm.step(refined))
        rows.append(ModuleCost("CodeLSTM", _params(model.code_lstm), sum(macs.values()), seq_len, "frame"))

    macs = count_macs(model.depth_net, lambda: model.depth_net(image, refined))
    rows.append(ModuleCost("DepthNet", _params(model.depth_net), sum(macs.values()), seq_len, "frame"))

    pose = model.pose_net
    depth = torch.ones(1, 1, h, w)
    code = refined if pose.code_dim is not None else None
    pair_flow = torch.zeros(1, 2, h, w) if pose.use_flow else None
    macs = count_macs(pose, lambda: pose(image, depth, image, depth, code, code, with_mask=True, flow=pair_flow))
    mask_macs = sum(v for k, v in macs.items() if k.startswith("mask_decoder"))
    n_tc = sum(len(p) for p in tc_pairs(seq_len, cfg.loss.tc_spans, cfg.loss.tc_window).values()) if m.use_tc else 0
    rows.append(
        ModuleCost(
            "PoseMaskNet (pose)", _params(pose, exclude="mask_decoder"), sum(macs.values()) - mask_macs, seq_len - 1 + n_tc, "pair"
        )
    )
    if pose.mask_decoder is not None:
        rows.append(ModuleCost("PoseMaskNet (mask)", _params(pose, prefix="mask_decoder"), mask_macs, seq_len - 1, "pair"))

    if model.discriminator is not None:
        disc = model.discriminator
        macs = count_macs(disc, lambda: disc(image, image))
        rows.append(ModuleCost("Discriminator", _params(disc), sum(macs.values()), 4 * (seq_len - 1), "image"))

    inference = sum(r.macs_per_item for r in rows if r.module not in ("PoseMaskNet (mask)", "Discriminator"))
    return {
        "height": h,
        "width": w,
        "seq_len": seq_len,
        "encoder_channels": list(m.encoder_channels),
        "tc_pairs_per_clip": n_tc,
        "units": "MACs (multiply-accumulates; FLOPs = 2 x MACs)",
        "modules": [dict(asdict(r), macs_per_clip=r.macs_per_clip) for r in rows],
        "total_params": sum(r.params for r in rows),
        "generator_params": sum(r.params for r in rows if r.module != "Discriminator"),
        "inference_macs_per_frame": inference,
        "training_macs_per_clip": sum(r.macs_per_clip for r in rows),
    }


def _fmt_params(n: int) -> str:
    return f"{n / 1e6:.3f} M"


def _fmt_macs(n: int) -> str:
    return f"{n / 1e9:.3f} G" if n >= 1e7 or n == 0 else f"{n / 1e6:.3f} M"


def format_summary(summary: dict[str, Any]) -> str:
    """The summary as an aligned text table."""
    header = ["module", "params", "MACs/item", "item", "items/clip", "MACs/clip"]
    lines = [
        [r["module"], _fmt_params(r["params"]), _fmt_macs(r["macs_per_item"]), r["item"], str(r["items_per_clip"]), _fmt_macs(r["macs_per_clip"])]
        for r in summary["modules"]
    ]
    lines.append(["total", _fmt_params(summary["total_params"]), "", "", "", _fmt_macs(summary["training_macs_per_clip"])])
    widths = [max(len(row[i]) for row in [header] + lines) for i in range(len(header))]

    def render(row: list[str]) -> str:
        return "  ".join(c.ljust(widths[i]) if i in (0, 3) else c.rjust(widths[i]) for i, c in enumerate(row)).rstrip()

    rule = "-" * len(render(header))
    out = [
        f"model at {summary['height']}x{summary['width']}, clip of {summary['seq_len']} frames, "
        f"encoder channels {summary['encoder_channels']}, {summary['tc_pairs_per_clip']} TC pairs per clip",
        f"compute in {summary['units']}",
        render(header),
        rule,
        *[render(r) for r in lines[:-1]],
        rule,
        render(lines[-1]),
        f"generator parameters: {_fmt_params(summary['generator_params'])}",
        f"inference per frame (flow encoder + LSTM + DepthNet + pose): {_fmt_macs(summary['inference_macs_per_frame'])}",
        f"training clip forward (generator + discriminator steps, no backward): {_fmt_macs(summary['training_macs_per_clip'])}",
    ]
    return "\n".join(out)
