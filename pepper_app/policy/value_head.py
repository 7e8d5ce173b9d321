"""The scalar value head that sits on the policy's trunk (shared features, one forward).

Zero-initialised as in lm-human-preferences, so the first advantages equal the
(whitened) returns and the critic cannot mislead the first policy updates.
"""

from __future__ import annotations

import torch
from torch import nn


class ValueHead(nn.Module):
    """One zero-initialised linear map from the trunk's hidden size to a scalar value."""

    def __init__(self, hidden_size: int) -> None:
        super().__init__()
        self.linear = nn.Linear(hidden_size, 1)
        nn.init.zeros_(self.linear.weight)
        nn.init.zeros_(self.linear.bias)

    def forward(self, hidden: torch.Tensor) -> torch.Tensor:
        """(batch, seq, hidden) trunk states -> (batch, seq) values."""
        result: torch.Tensor = self.linear(hidden.to(self.linear.weight.dtype)).squeeze(-1)
        return result
