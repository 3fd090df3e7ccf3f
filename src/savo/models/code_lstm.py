"""Sequential aggregation U of Sec. 3.2: c'_t, h_t = U(c_t, h_{t-1}).

An LSTM runs over the codes of a sequence; the refined code is residual,
``c'_t = c_t + W h_t``, with ``W`` initialised small so that early training behaves
like the "+code" model and the LSTM adds history as it learns. :meth:`CodeLSTM.forward`
runs a whole sequence, :meth:`CodeLSTM.step` one frame (streaming inference); both give
the same outputs for the same inputs.

State: ``(h, c)``, each (num_layers, B, hidden); ``None`` means zeros (start of a stream).
"""

from __future__ import annotations

import torch
from torch import nn

from savo.utils.shapes import check_shape

__all__ = ["CodeLSTM", "LSTMState"]

LSTMState = tuple[torch.Tensor, torch.Tensor]

#: Scale of the residual projection's initial weights (small: start close to c' = c).
_RESIDUAL_INIT_SCALE = 0.1


class CodeLSTM(nn.Module):
    def __init__(self, code_dim: int = 128, hidden: int = 128, num_layers: int = 1):
        super().__init__()
        self.code_dim = code_dim
        self.hidden = hidden
        self.num_layers = num_layers
        self.lstm = nn.LSTM(code_dim, hidden, num_layers=num_layers, batch_first=True)
        self.project = nn.Linear(hidden, code_dim)
        with torch.no_grad():
            self.project.weight.mul_(_RESIDUAL_INIT_SCALE)
            self.project.bias.zero_()

    def forward(self, codes: torch.Tensor, state: LSTMState | None = None) -> tuple[torch.Tensor, LSTMState]:
        """codes (B, L, D), state or None -> refined codes (B, L, D), state after the last frame."""
        check_shape("codes", codes, ("B", "L", self.code_dim), "CodeLSTM")
        hidden, state = self.lstm(codes, state)
        return codes + self.project(hidden), state

    def step(self, code: torch.Tensor, state: LSTMState | None = None) -> tuple[torch.Tensor, LSTMState]:
        """code (B, D), state or None -> refined code (B, D), new state."""
        check_shape("code", code, ("B", self.code_dim), "CodeLSTM.step")
        refined, state = self.forward(code.unsqueeze(1), state)
        return refined.squeeze(1), state
