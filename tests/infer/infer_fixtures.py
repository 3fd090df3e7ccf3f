"""Builders for the inference tests: tiny untrained checkpoints and a synthetic moving scene."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

TINY = [
    "model.encoder_channels=[8,8,16,16,16,16]",
    "model.code_dim=16",
    "model.lstm_hidden=16",
    "data.height=64",
    "data.width=96",
    "data.seq_len=5",
    "loss.tc_spans=[2,4]",
]


def make_checkpoint(path: Path, overrides: list[str] = (), seed: int = 0) -> Path:
    from savo.config import load_config
    from savo.models.sequence_model import SequenceModel
    from savo.train.checkpoint import make_checkpoint as assemble
    from savo.train.checkpoint import save_checkpoint

    cfg = load_config("cpu", TINY + list(overrides))
    torch.manual_seed(seed)
    model = SequenceModel.from_config(cfg)
    # Untrained BatchNorm statistics are 0/1; give them non-trivial values so eval mode
    # actually uses them (a mix-up of train/eval would show).
    # Untrained output layers give nearly constant outputs; amplify them (and the LSTM's
    # residual) so that the outputs depend visibly on the inputs and the state.
    amplified = (".outputs.", "flow_encoder.to_code.", "code_lstm.project.", "pose_net.rotation.", "pose_net.translation.")
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
        for name, p in model.named_parameters():
            if name.endswith("weight") and any(a in name for a in amplified):
                p.mul_(10.0)
    return save_checkpoint(path, assemble(step=7, config=cfg, model=model))


def scene_frames(n: int = 6, hw: tuple[int, int] = (90, 150), shift: int = 3, seed: int = 0) -> list[np.ndarray]:
    """A smooth random texture panning right by ``shift`` px a frame (so the flow is non-zero)."""
    import cv2

    rng = np.random.default_rng(seed)
    h, w = hw
    big = (rng.random((h, w + shift * n + 8, 3)) * 255).astype(np.uint8)
    big = cv2.GaussianBlur(big, (0, 0), 2.0)
    big = cv2.normalize(big, None, 0, 255, cv2.NORM_MINMAX)
    return [np.ascontiguousarray(big[:, shift * i : shift * i + w]) for i in range(n)]


def write_folder(folder: Path, frames: list[np.ndarray], names: list[str] | None = None) -> Path:
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    for i, f in enumerate(frames):
        name = names[i] if names else f"{i:06d}.png"
        cv2.imwrite(str(folder / name), f if f.ndim == 2 else f[:, :, ::-1])  # grey, or RGB
    return folder
