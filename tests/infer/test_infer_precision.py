"""The online engine's fast paths: the flow overlap changes nothing, bf16 stays close to fp32,
``auto`` picks what the machine supports."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import savo
from infer_fixtures import scene_frames
from savo.errors import ArgumentError
from savo.infer.engine.precision import choose_precision


def _run(ckpt, frames, **kw):
    vo = savo.Odometry.from_checkpoint(ckpt, device="cpu", **kw)
    depths = [vo.step(f)[0] for f in frames]
    vo.close()
    return vo, np.stack(depths), vo.trajectory


def test_flow_overlap_gives_the_serial_results(tiny_ckpt):
    frames = scene_frames(6)
    _, d_serial, t_serial = _run(tiny_ckpt, frames, precision="fp32", overlap_flow=False)
    vo, d_overlap, t_overlap = _run(tiny_ckpt, frames, precision="fp32", overlap_flow=True)
    assert vo.overlap_flow
    np.testing.assert_allclose(d_overlap, d_serial, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(t_overlap, t_serial, rtol=1e-6, atol=1e-9)


def test_folded_batchnorm_gives_the_unfolded_results(tiny_ckpt):
    frames = scene_frames(6)
    vo_plain, d_plain, t_plain = _run(tiny_ckpt, frames, precision="fp32", fold_batchnorm=False)
    vo, d_folded, t_folded = _run(tiny_ckpt, frames, precision="fp32")  # from_checkpoint folds by default
    assert vo_plain.folded_batchnorms == 0 and vo.folded_batchnorms > 0
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in vo.model.modules())
    np.testing.assert_allclose(d_folded, d_plain, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(t_folded, t_plain, rtol=1e-4, atol=1e-6)


def test_bf16_is_close_to_fp32(tiny_ckpt):
    frames = scene_frames(6)
    _, d32, t32 = _run(tiny_ckpt, frames, precision="fp32")
    vo, d16, t16 = _run(tiny_ckpt, frames, precision="bf16")
    assert vo.precision == "bf16" and d16.dtype == np.float32 and t16.dtype == np.float64
    rel = np.abs(d16 - d32) / d32
    assert np.median(rel) < 0.02  # bf16 keeps ~3 significant digits in the convolutions
    step32 = np.linalg.norm(np.diff(t32[:, :3, 3], axis=0), axis=1)
    step16 = np.linalg.norm(np.diff(t16[:, :3, 3], axis=0), axis=1)
    np.testing.assert_allclose(step16, step32, rtol=0.1, atol=1e-4)


def test_auto_follows_the_cpu_and_the_override(monkeypatch):
    cpu = torch.device("cpu")
    monkeypatch.delenv("SAVO_PRECISION", raising=False)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: True)
    assert choose_precision("auto", cpu) == ("bf16", "auto: this CPU has AMX")
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False)
    precision, reason = choose_precision("auto", cpu)
    assert precision == "fp32" and "no bf16 matrix units" in reason  # the fallback says why
    assert choose_precision("bf16", cpu) == ("bf16", "requested")
    monkeypatch.setenv("SAVO_PRECISION", "fp32")
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: True)
    assert choose_precision("auto", cpu)[0] == "fp32"
    with pytest.raises(ArgumentError, match="precision must be one of"):
        choose_precision("fp8", cpu)
