"""The names ``[agent] history_encoder`` and ``[agent] input_norm`` take, without torch.

:mod:`pomsrl.agents.config` checks a config against them, and a config must load without torch
(a baseline-only ``pomsrl evaluate`` never needs it); :mod:`pomsrl.agents.networks` implements them.
"""

from __future__ import annotations

HISTORY_ENCODERS = ("dense", "conv", "pool")
"""How actor and critics read the h-history s^h = (s_{t-h+1}, ..., s_t) of d-entry states
(``agent.history_encoder``): "dense", the MLP's first layer over all h * d entries; "conv", a
learned strided temporal convolution (:class:`~pomsrl.agents.networks.HistoryWindows`); "pool",
fixed means of blocks of states (:class:`~pomsrl.agents.networks.HistoryPooling`). Both of the
latter feed the newest state to the MLP in full. docs/agents.md, "A cheaper history", has their costs."""

INPUT_NORMS = ("none", "warmup")
"""Where the input statistics come from: nowhere (mean 0, std 1), or the warm-up's states."""
