"""CodeLSTM: streaming one frame at a time gives exactly the whole-sequence result."""

from __future__ import annotations

import torch

from savo.models import CodeLSTM


def test_step_by_step_equals_whole_sequence():
    torch.manual_seed(0)
    lstm = CodeLSTM(code_dim=12, hidden=20, num_layers=2)
    codes = torch.randn(3, 7, 12)
    whole, (h_whole, c_whole) = lstm(codes)
    state = None
    steps = []
    for t in range(codes.shape[1]):
        refined, state = lstm.step(codes[:, t], state)
        steps.append(refined)
    assert torch.allclose(torch.stack(steps, 1), whole, atol=1e-6)
    assert torch.allclose(state[0], h_whole, atol=1e-6) and torch.allclose(state[1], c_whole, atol=1e-6)
    # Resuming from a state continues the same sequence.
    first, mid = lstm(codes[:, :4])
    rest, _ = lstm(codes[:, 4:], mid)
    assert torch.allclose(torch.cat([first, rest], 1), whole, atol=1e-6)


def test_refined_code_uses_history_and_starts_close_to_the_code():
    torch.manual_seed(0)
    lstm = CodeLSTM(code_dim=16, hidden=16)
    codes = torch.randn(1, 5, 16)
    refined, _ = lstm(codes)
    assert refined.shape == codes.shape
    # Residual with a small initial projection: c' is near c at initialisation ...
    assert (refined - codes).abs().max() < 0.5 * codes.abs().max()
    # ... and the last refined code depends on earlier codes (history).
    other = codes.clone()
    other[:, 0] += 1.0
    assert not torch.allclose(lstm(other)[0][:, -1], refined[:, -1])
