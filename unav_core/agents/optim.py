"""Per-member Adam with per-member gradient clipping, over one flat parameter buffer: the optimiser
the learners share (:class:`MemberAdam`, :func:`optimizer_step`).

All of a network's parameters and gradients live in one contiguous buffer each, laid out row by
row: a population's networks (:mod:`unav_core.agents.population`) hold every parameter's member
rows on a leading axis, and row ``r``'s share of every parameter is one contiguous block of the
buffer. So an Adam step is one pass of PyTorch's fused Adam kernel over the rows that step, the
per-member gradient norm one ``vector_norm`` over a ``(rows, block)`` view and the clip one
scale, instead of a few operations per tensor (the per-op overhead dominated the small networks'
updates on CPU).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from .nets import NonFiniteError

# Row-major views of a population's parameters are strided; autograd accumulates into them in place all the same.
warnings.filterwarnings("ignore", message="grad and param do not obey the gradient layout contract")


class MemberAdam:
    """Per-member Adam (Kingma & Ba 2015; ``torch.optim.Adam``'s update, no weight decay) over one flat
    buffer: each member (row) has its own moments and step count, and :func:`optimizer_step` clips each
    member's gradient by its own norm.

    The parameters become views into one contiguous tensor, their ``.grad`` views into a
    second one, so a step is one fused kernel over all parameters at once instead
    of a Python loop over tensors. A parameter without gradient counts as gradient 0.

    Parameters
    ----------
    params
        The parameters to optimise (moved into the flat buffer in this order).
    lr, betas, eps
        Step size, moment decay rates and denominator offset, as in ``torch.optim.Adam``.
    rows
        R: every parameter holds R independent rows on its leading axis (a population's members,
        SAC's twin critics); 1: one network of any shapes. Each row has its own step count t, takes
        a step only where :meth:`step` says so, and :func:`optimizer_step` clips each row's
        gradient by its own norm (Adam is elementwise: each row's step is the one it would take alone).

    Raises
    ------
    ValueError
        If ``rows`` > 1 and a parameter's leading axis is not ``rows`` long.
    """

    def __init__(self, params, *, lr: float, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
                 rows: int = 1):
        self.params = list(params)
        self.rows = int(rows)
        self.lr, self.betas, self.eps = float(lr), betas, float(eps)
        self.flat = flatten_parameters(self.params, rows=self.rows)
        self.grad = torch.zeros_like(self.flat)
        for p, view in zip(self.params, _row_views(self.grad, self.params, self.rows)):
            p.grad = view  # backward accumulates in place
        self.exp_avg = torch.zeros_like(self.flat)
        self.exp_avg_sq = torch.zeros_like(self.flat)
        self._steps = [torch.zeros(()) for _ in range(self.rows)]  # t per row, tensors as the fused kernel reads them

    @property
    def row_steps(self) -> list[int]:
        """Steps each row has taken so far (t per row)."""
        return [int(t) for t in self._steps]

    @property
    def steps(self) -> int:
        """Steps taken so far (t), where every row has taken as many.

        Raises
        ------
        ValueError
            If the rows have taken different numbers of steps (read :attr:`row_steps`).
        """
        counts = set(self.row_steps)
        if len(counts) > 1:
            raise ValueError(f"the rows have taken different numbers of steps {self.row_steps}: read row_steps")
        return counts.pop()

    def zero_grad(self) -> None:
        """Zero the flat gradient (the parameters' ``.grad`` views with it)."""
        self.grad.zero_()

    def row_grad_norms(self) -> torch.Tensor:
        """‖g_r‖ of each row's gradient over its share of every parameter, ``(R,)``: one norm of the flat buffer."""
        return torch.linalg.vector_norm(self.grad.view(self.rows, -1), dim=1)

    def scale_rows(self, scale: torch.Tensor) -> None:
        """Multiply row r's gradient by ``scale[r]``."""
        self.grad.view(self.rows, -1).mul_(scale.unsqueeze(1))

    @torch.no_grad()
    def step(self, active: Sequence[bool] | None = None) -> None:
        """One Adam step of every row (or of the ``active`` ones; the others do not change at all):
        m ← β₁m + (1−β₁)g, v ← β₂v + (1−β₂)g², θ ← θ − lr·m̂ / (√v̂ + ε), with the bias corrections
        m̂ = m / (1 − β₁ᵗ), v̂ = v / (1 − β₂ᵗ) of each row's own t — one pass of PyTorch's fused Adam
        kernel (the one ``torch.optim.Adam(fused=True)`` runs) over the rows' blocks."""
        rows = range(self.rows) if active is None else [r for r in range(self.rows) if active[r]]
        if not rows:
            return
        b1, b2 = self.betas
        blocks = [buffer.view(self.rows, -1) for buffer in (self.flat, self.grad, self.exp_avg, self.exp_avg_sq)]
        params, grads, exp_avgs, exp_avg_sqs = ([b[r] for r in rows] for b in blocks)
        steps = [self._steps[r] for r in rows]
        torch._foreach_add_(steps, 1)
        torch._fused_adam_(params, grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False, lr=self.lr,
                           beta1=b1, beta2=b2, weight_decay=0.0, eps=self.eps, maximize=False)

    def state_dict(self) -> dict[str, Any]:
        """Moments and per-row step counts (the parameters are saved with their modules)."""
        return {"steps": self.row_steps, "exp_avg": self.exp_avg.clone(), "exp_avg_sq": self.exp_avg_sq.clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`.

        Raises
        ------
        ValueError
            If the saved moments belong to a different number of parameters or rows.
        """
        if state["exp_avg"].shape != self.flat.shape:
            raise ValueError(f"optimizer state holds {state['exp_avg'].numel()} values, these parameters have "
                             f"{self.flat.numel()}: the checkpoint was written for another network size")
        steps = list(state["steps"])
        if len(steps) != self.rows:
            raise ValueError(f"optimizer state has step counts for {len(steps)} rows, this optimiser has {self.rows}")
        for t, saved in zip(self._steps, steps):
            t.fill_(int(saved))
        self.exp_avg.copy_(state["exp_avg"])
        self.exp_avg_sq.copy_(state["exp_avg_sq"])

    def rows_state_dict(self, start: int, stop: int) -> dict[str, Any]:
        """Rows ``start:stop`` as the :meth:`state_dict` of an optimiser over theirs alone (a member's, cloned)."""
        return {"steps": self.row_steps[start:stop],
                **{k: getattr(self, k).view(self.rows, -1)[start:stop].reshape(-1).clone() for k in MOMENTS}}


MOMENTS = ("exp_avg", "exp_avg_sq")
"""The flat buffers of a :class:`MemberAdam` that hold one value per parameter entry."""


def stack_row_states(states: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The inverse of :meth:`MemberAdam.rows_state_dict`: one state dict from the members' own, in row order."""
    return {"steps": [t for s in states for t in s["steps"]], **{k: torch.cat([s[k] for s in states]) for k in MOMENTS}}


def _row_views(flat: torch.Tensor, params: Sequence[torch.Tensor], rows: int) -> list[torch.Tensor]:
    """Views of ``flat`` shaped as ``params``: row r of every parameter in row r's block, in parameter order."""
    if rows > 1:
        bad = [tuple(p.shape) for p in params if p.ndim == 0 or p.shape[0] != rows]
        if bad:
            raise ValueError(f"MemberAdam(rows={rows}): every parameter needs a leading axis of {rows} rows, got {bad}")
    block, views, offset = flat.view(rows, -1), [], 0
    for p in params:
        n = p.numel() // rows
        views.append(block[:, offset:offset + n].view(p.shape))
        offset += n
    return views


def flatten_parameters(params: list[nn.Parameter], *, rows: int = 1) -> torch.Tensor:
    """Move ``params`` into one contiguous tensor laid out row by row (each becomes a view of it, values
    kept; ``rows`` as in :class:`MemberAdam`); return it."""
    flat = torch.cat([p.detach().reshape(rows, -1) for p in params], dim=1).reshape(-1) if params else torch.zeros(0)
    for p, view in zip(params, _row_views(flat, params, rows)):
        p.data = view
    return flat


def optimizer_step(loss: torch.Tensor, optimizer: MemberAdam, *, max_grad_norm: float | None, what: str,
                   active: Sequence[bool] | None = None) -> None:
    """Backpropagate ``loss`` and step, refusing NaN/inf in the loss or the gradient.

    With ``max_grad_norm`` each row's gradient is scaled by ``min(1, max_grad_norm / (‖g_r‖ + 1e-6))``
    first (``torch.nn.utils.clip_grad_norm_``'s global-norm clip, per member of a population);
    ``active`` (one flag per row): the rows that step (the others' losses must not reach them).

    Raises
    ------
    NonFiniteError
        Before any parameter changes, naming ``what`` and the offending value.
    """
    optimizer.zero_grad()
    loss.backward()
    norms = optimizer.row_grad_norms()
    if not bool(torch.isfinite(norms).all()):  # the one host read of the step: a NaN/inf loss gives NaN gradients
        if not bool(torch.isfinite(loss)):
            raise NonFiniteError(f"{what} is {loss.detach().item()}; the update was not applied")
        raise NonFiniteError(f"gradient norm of {what} is {norms.tolist()} (per row); the update was not applied")
    if max_grad_norm is not None:
        optimizer.scale_rows((max_grad_norm / (norms + 1e-6)).clamp_(max=1.0))
    optimizer.step(active)
