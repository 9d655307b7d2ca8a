"""Adam over a fixed list of tensors in one fused kernel per step, without torch.optim's bookkeeping.

``torch.optim.Adam(fused=True)`` runs the same kernel, but on networks this small its Python
side (grouping tensors by device, hooks, lazy state) costs about 0.25 ms per step, several times
the kernel and 8% of a DDPG update (``benchmarks/ddpg_update.py``). The agent's parameter lists
never change, so that work can be done once.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch


class Adam:
    """Adam (Kingma & Ba 2015, Algorithm 1) with bias correction, no weight decay, no AMSGrad.

    The same update as ``torch.optim.Adam(params, lr, betas, eps)`` (tests compare the two).

    :param parameters: the tensors to optimise; every one must have a gradient at each step.
    :param lr: step size.
    :param betas: decay rates of the first and second moment estimates.
    :param eps: added to the root of the second moment, against division by zero.
    """

    def __init__(
        self,
        parameters: Sequence[torch.Tensor],
        lr: float,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        self.parameters = list(parameters)
        self.lr, self.betas, self.eps = lr, betas, eps
        self.exp_avgs = [torch.zeros_like(p) for p in self.parameters]
        self.exp_avg_sqs = [torch.zeros_like(p) for p in self.parameters]
        self.steps = torch.zeros((), dtype=torch.float32)

    def zero_grad(self) -> None:
        for parameter in self.parameters:
            parameter.grad = None

    @torch.no_grad()
    def step(self) -> None:
        grads = [p.grad for p in self.parameters]
        if any(g is None for g in grads):
            missing = [i for i, g in enumerate(grads) if g is None]
            raise RuntimeError(f"Adam.step: parameters {missing} have no gradient; run backward first")
        self.steps += 1
        torch._fused_adam_(
            self.parameters,
            grads,  # type: ignore[arg-type]
            self.exp_avgs,
            self.exp_avg_sqs,
            [],
            [self.steps] * len(self.parameters),  # read, not written, by the kernel: one counter serves all
            lr=self.lr,
            beta1=self.betas[0],
            beta2=self.betas[1],
            weight_decay=0.0,
            eps=self.eps,
            amsgrad=False,
            maximize=False,
        )

    def state_dict(self) -> dict[str, Any]:
        return {
            "step": self.steps.clone(),
            "exp_avg": [m.clone() for m in self.exp_avgs],
            "exp_avg_sq": [v.clone() for v in self.exp_avg_sqs],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        shapes = [tuple(p.shape) for p in self.parameters]
        for key in ("exp_avg", "exp_avg_sq"):
            saved = [tuple(t.shape) for t in state[key]]
            if saved != shapes:
                raise ValueError(f"Adam state {key!r} has shapes {saved}, this optimiser's parameters {shapes}")
        self.steps.copy_(state["step"])
        for mine, saved in zip(self.exp_avgs + self.exp_avg_sqs, [*state["exp_avg"], *state["exp_avg_sq"]]):
            mine.copy_(saved)
