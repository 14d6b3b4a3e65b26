"""Adam over one flat parameter buffer, and the guarded optimiser step the learners share.

All of a network's parameters and gradients live in one contiguous buffer each, so an Adam step
is one pass of PyTorch's fused Adam kernel and the global-norm gradient clip one norm and one
scale, instead of a few operations per tensor (each elementwise pass over the buffers costs
memory traffic; the per-op overhead dominated the small networks' updates on CPU).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from .nets import NonFiniteError


class FlatAdam:
    """Adam (Kingma & Ba 2015; ``torch.optim.Adam``'s update, no weight decay) over one flat buffer.

    The parameters become views into one contiguous tensor, their ``.grad`` views into a
    second one, so a step is one fused kernel over all parameters at once instead
    of a Python loop over tensors. Every parameter takes part in every step (the learners'
    losses reach all of them); a parameter without gradient counts as gradient 0.

    Parameters
    ----------
    params
        The parameters to optimise (moved into the flat buffer in this order).
    lr, betas, eps
        Step size, moment decay rates and denominator offset, as in ``torch.optim.Adam``.
    members
        0: one network. S > 0: the parameters of S members of a population, each parameter holding
        the members' rows on its leading axis; :func:`optimizer_step` then clips each member's
        gradient by its own norm (Adam is elementwise: each member's step is its own anyway).
    """

    def __init__(self, params, *, lr: float, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
                 members: int = 0):
        self.params = list(params)
        self.members = members
        self.lr, self.betas, self.eps = float(lr), betas, float(eps)
        self.flat = flatten_parameters(self.params)
        self.grad = torch.zeros_like(self.flat)
        offset = 0
        for p in self.params:
            p.grad = self.grad[offset:offset + p.numel()].view_as(p)  # backward accumulates in place
            offset += p.numel()
        self.exp_avg = torch.zeros_like(self.flat)
        self.exp_avg_sq = torch.zeros_like(self.flat)
        self._step = torch.zeros(())  # t, as a tensor because the fused kernel reads it so

    @property
    def steps(self) -> int:
        """Steps taken so far (t)."""
        return int(self._step)

    def zero_grad(self) -> None:
        """Zero the flat gradient (the parameters' ``.grad`` views with it)."""
        self.grad.zero_()

    def member_grad_norms(self) -> torch.Tensor:
        """‖g_s‖ of each member's gradient over its rows of every parameter, ``(S,)``."""
        rows = [torch.linalg.vector_norm(p.grad.view(self.members, -1), dim=1) for p in self.params]
        return torch.linalg.vector_norm(torch.stack(rows), dim=0)

    def scale_members(self, scale: torch.Tensor) -> None:
        """Multiply member s's gradient by ``scale[s]`` (every parameter's rows of that member)."""
        for p in self.params:
            p.grad.mul_(scale.view(self.members, *[1] * (p.grad.ndim - 1)))

    @torch.no_grad()
    def step(self) -> None:
        """One Adam step: m ← β₁m + (1−β₁)g, v ← β₂v + (1−β₂)g², θ ← θ − lr·m̂ / (√v̂ + ε), with the
        bias corrections m̂ = m / (1 − β₁ᵗ), v̂ = v / (1 − β₂ᵗ) — in one pass of PyTorch's fused Adam
        kernel over the flat buffers (the kernel ``torch.optim.Adam(fused=True)`` runs)."""
        self._step += 1
        b1, b2 = self.betas
        torch._fused_adam_([self.flat], [self.grad], [self.exp_avg], [self.exp_avg_sq], [], [self._step],
                           amsgrad=False, lr=self.lr, beta1=b1, beta2=b2, weight_decay=0.0, eps=self.eps,
                           maximize=False)

    def state_dict(self) -> dict[str, Any]:
        """Moments and step count (the parameters are saved with their modules)."""
        return {"steps": self.steps, "exp_avg": self.exp_avg.clone(), "exp_avg_sq": self.exp_avg_sq.clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`.

        Raises
        ------
        ValueError
            If the saved moments belong to a different number of parameters.
        """
        if state["exp_avg"].shape != self.flat.shape:
            raise ValueError(f"optimizer state holds {state['exp_avg'].numel()} values, these parameters have "
                             f"{self.flat.numel()}: the checkpoint was written for another network size")
        self._step.fill_(int(state["steps"]))
        self.exp_avg.copy_(state["exp_avg"])
        self.exp_avg_sq.copy_(state["exp_avg_sq"])


def flatten_parameters(params: list[nn.Parameter]) -> torch.Tensor:
    """Move ``params`` into one contiguous tensor (each becomes a view of it, values kept); return it."""
    flat = torch.cat([p.detach().reshape(-1) for p in params])
    offset = 0
    for p in params:
        p.data = flat[offset:offset + p.numel()].view_as(p)
        offset += p.numel()
    return flat


def optimizer_step(loss: torch.Tensor, optimizer: FlatAdam, *, max_grad_norm: float | None, what: str) -> None:
    """Backpropagate ``loss`` and step, refusing NaN/inf in the loss or the gradient.

    With ``max_grad_norm`` the gradient is scaled by ``min(1, max_grad_norm / (‖g‖ + 1e-6))``
    first (``torch.nn.utils.clip_grad_norm_``'s global-norm clip); for a population's optimiser
    (``FlatAdam(members=S)``) each member's gradient by its own norm ‖g_s‖, as it would be alone.

    Raises
    ------
    NonFiniteError
        Before any parameter changes, naming ``what`` and the offending value.
    """
    if not torch.isfinite(loss):
        raise NonFiniteError(f"{what} is {loss.detach().item()}; the update was not applied")
    optimizer.zero_grad()
    loss.backward()
    if optimizer.members:
        norms = optimizer.member_grad_norms()
        if not bool(torch.isfinite(norms).all()):
            raise NonFiniteError(f"gradient norm of {what} is {norms.tolist()} (per member); the update was not "
                                 "applied")
        if max_grad_norm is not None:
            optimizer.scale_members((max_grad_norm / (norms + 1e-6)).clamp_(max=1.0))
    else:
        norm = float(torch.linalg.vector_norm(optimizer.grad))
        if not np.isfinite(norm):
            raise NonFiniteError(f"gradient norm of {what} is {norm}; the update was not applied")
        if max_grad_norm is not None:
            optimizer.grad.mul_(min(1.0, max_grad_norm / (norm + 1e-6)))
    optimizer.step()
