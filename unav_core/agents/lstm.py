"""The LSTM core of Eq. 12–17 with a member axis: one step while acting, a whole minibatch in replay.

:class:`MemberLSTM` holds the weights of S independent one-layer LSTMs (a population's members,
:mod:`unav_core.agents.population`; a learner alone is a population of one) stacked on a leading
axis, so one batched matrix product serves every member. Each member's weights are the four
tensors of a ``torch.nn.LSTM`` layer (``weight_ih (4H, I)``, ``weight_hh (4H, H)``, ``bias_ih``,
``bias_hh``; gate order i, f, g, o) and initialised as the learners always were: orthogonal
weights, zero biases.

* Acting, one step: :meth:`MemberLSTM.step`, Eq. 12–17 written out.
* Replay with episode starts inside the sequences (the rollout schedule): :func:`masked_lstm`,
  a hand-written LSTM over ``(L, S, B)`` with its own backward pass: the input projection of all
  steps is one batched matrix product, the state is zeroed at episode starts (a multiply by the
  ``keep`` mask, the same resets the rollout made), and the weight gradients are one batched
  product each over all steps. Its results equal a per-step ``nn.LSTMCell`` loop with resets
  (tested to 1e-5).
* Replay without resets (whole episodes, Algorithm 1's schedule): ``torch.lstm``, the kernel
  ``nn.LSTM`` runs, per member over its own weights (several times faster on long sequences of a
  small batch than the step loop).
"""

from __future__ import annotations

import torch
from torch import nn


class _MaskedLSTM(torch.autograd.Function):
    """Eq. 12–17 over ``(L, S, B)`` steps with resets, forward and backward written out.

    Inputs: ``x (L, S, B, I)``, ``h0, c0 (S, B, H)``, ``keep (L, S, B, 1)`` (0 zeroes the state
    before that step), ``w_ih (S, 4H, I)``, ``w_hh (S, 4H, H)``, ``bias (S, 4H)`` (= b_ih + b_hh);
    gate order i, f, g, o as in ``nn.LSTM``; member ``s`` uses its own weights only. Returns the
    hidden states ``(L, S, B, H)``. No gradient flows to ``h0``, ``c0`` (truncated BPTT: the stored
    state is a constant) or ``keep``.

    Both tanh of Eq. 15 and 17 are computed as tanh(z) = 2σ(2z) − 1: on AVX2 CPUs
    ``torch.sigmoid`` runs 2–3× faster than ``torch.tanh`` (``benchmarks/bench_lstm.py``,
    ``benchmarks/README.md``). The candidate's pre-activation is doubled in the weights, so one
    sigmoid covers all four gates, and the cell state is carried doubled (c̃ = 2C, exact in
    floating point), so tanh(C_t) = 2σ(c̃_t) − 1 costs a sigmoid and one fused multiply-add;
    where tanh is as fast as sigmoid (AVX-512) that is one elementwise call more per step.
    The results equal ``nn.LSTM``'s to float32 rounding (tested to 1e-5).
    """

    @staticmethod
    def forward(ctx, x, h0, c0, keep, w_ih, w_hh, bias):
        L, S, B, n_in = x.shape
        H = h0.shape[-1]
        x_by_member = x.transpose(0, 1).reshape(S, L * B, n_in)
        x_proj = torch.baddbmm(bias.unsqueeze(1), x_by_member, w_ih.transpose(1, 2))  # x_t W_ih + b, all steps
        x_proj = x_proj.view(S, L, B, 4 * H).transpose(0, 1).contiguous()  # (L, S, B, 4H)
        x_proj[..., 2 * H:3 * H] *= 2  # g's pre-activation doubled: σ(2z) gives tanh(z) below
        w_hh_scaled = w_hh.clone()
        w_hh_scaled[:, 2 * H:3 * H] *= 2
        w_hh_scaled = w_hh_scaled.transpose(1, 2)  # (S, H, 4H)
        gates = torch.empty(L, S, B, 4 * H)  # activated i, f, g, o per step
        h_in = torch.empty(L, S, B, H)  # h_{t−1} entering step t, after the reset
        c2_in = torch.empty(L, S, B, H)  # 2C_{t−1} entering step t, after the reset
        h_out = torch.empty(L, S, B, H)
        c2_out = torch.empty(L, S, B, H)
        tanh_c = torch.empty(L, S, B, H)
        pre = torch.empty(S, B, 4 * H)
        minus_one = torch.tensor(-1.0)
        h, c2 = h0, 2 * c0
        steps = zip(keep.unbind(0), x_proj.unbind(0), h_in.unbind(0), c2_in.unbind(0), gates.unbind(0),
                    h_out.unbind(0), c2_out.unbind(0), tanh_c.unbind(0))  # per-step views, made once
        for keep_t, x_t, h_t_in, c2_t_in, act, h_t, c2_t, tanh_c_t in steps:
            torch.mul(h, keep_t, out=h_t_in)
            torch.mul(c2, keep_t, out=c2_t_in)
            torch.baddbmm(x_t, h_t_in, w_hh_scaled, out=pre)  # pre-activations of i, f, 2·g, o
            torch.sigmoid(pre, out=act)  # Eq. 12–14: i_t, f_t, o_t; σ(2z_g) in g's slot
            i, f, g, o = act.chunk(4, dim=-1)
            torch.add(minus_one, g, alpha=2, out=g)  # Eq. 15: C̃_t = tanh(z_g) = 2σ(2z_g) − 1
            torch.mul(f, c2_t_in, out=c2_t).addcmul_(i, g, value=2)  # Eq. 16, doubled: 2C_t
            torch.add(minus_one, torch.sigmoid(c2_t, out=tanh_c_t), alpha=2, out=tanh_c_t)  # tanh(C_t)
            torch.mul(o, tanh_c_t, out=h_t)  # Eq. 17: h_t = o_t ⊙ tanh(C_t)
            h, c2 = h_t, c2_t
        ctx.save_for_backward(x_by_member, keep, w_ih, w_hh)
        ctx.intermediates = gates, h_in, c2_in, tanh_c
        return h_out

    @staticmethod
    def backward(ctx, grad_hs):
        x_by_member, keep, w_ih, w_hh = ctx.saved_tensors
        gates, h_in, c2_in, tanh_c = ctx.intermediates
        L, S, B, H = tanh_c.shape
        i, f, g, o = gates.chunk(4, dim=-1)
        # σ' = σ(1 − σ) for i, f, o; tanh' = 1 − tanh² for g; all steps at once, from the forward's values.
        act_grad = gates * (1 - gates)
        act_grad[..., 2 * H:3 * H] = 1 - g * g
        act_grad = act_grad.view(L, S, B, 4, H)
        # ∂C_t/∂(i, f, g)_t = (C̃_t, C_{t−1}, i_t), times the activation derivative: d pre = dC ⊙ this.
        via_c = torch.stack([g, c2_in, i], dim=3).mul_(act_grad[..., :3, :])
        via_c[..., 1, :] *= 0.5  # the carried cell state is 2C_{t−1}
        via_h = tanh_c * act_grad[..., 3, :]  # ∂h_t/∂o_t ⊙ σ'
        dh_dc = o * (1 - tanh_c * tanh_c)  # ∂h_t/∂C_t
        forget = f * keep  # ∂C_t/∂C_{t−1} through f_t, zero across a reset
        d_pre = torch.empty(L, S, B, 4, H)
        dh, dc = torch.zeros(S, B, H), torch.zeros(S, B, H)
        steps = zip(grad_hs.unbind(0), dh_dc.unbind(0), via_c.unbind(0), via_h.unbind(0), d_pre.unbind(0),
                    keep.unbind(0), forget.unbind(0))  # per-step views, made once
        for grad_h, dh_dc_t, via_c_t, via_h_t, d_pre_t, keep_t, forget_t in reversed(list(steps)):
            dh = dh + grad_h
            dc = dc.addcmul_(dh, dh_dc_t)
            torch.mul(dc.unsqueeze(2), via_c_t, out=d_pre_t[..., :3, :])
            torch.mul(dh, via_h_t, out=d_pre_t[..., 3, :])
            dh = torch.bmm(d_pre_t.view(S, B, 4 * H), w_hh).mul_(keep_t)
            dc = dc * forget_t
        d_by_member = d_pre.view(L, S, B, 4 * H).transpose(0, 1).reshape(S, L * B, 4 * H)
        grad_x = None
        if ctx.needs_input_grad[0]:
            grad_x = torch.bmm(d_by_member, w_ih).view(S, L, B, -1).transpose(0, 1)
        h_by_member = h_in.transpose(0, 1).reshape(S, L * B, H)
        d_t = d_by_member.transpose(1, 2)
        return (grad_x, None, None, None, torch.bmm(d_t, x_by_member), torch.bmm(d_t, h_by_member),
                d_by_member.sum(1))


class MemberLSTM(nn.Module):
    """S independent one-layer LSTMs (Eq. 12–17) with their weights stacked on a leading member axis.

    Parameters
    ----------
    members
        S.
    input_size, hidden_size
        I and H of every member.
    """

    def __init__(self, members: int, input_size: int, hidden_size: int):
        super().__init__()
        self.members, self.input_size, self.hidden_size = members, input_size, hidden_size
        four_h = 4 * hidden_size

        def orthogonal(n_in: int) -> nn.Parameter:
            return nn.Parameter(torch.stack([nn.init.orthogonal_(torch.empty(four_h, n_in), 1.0)
                                             for _ in range(members)]))

        self.weight_ih = orthogonal(input_size)
        self.weight_hh = orthogonal(hidden_size)
        self.bias_ih = nn.Parameter(torch.zeros(members, four_h))
        self.bias_hh = nn.Parameter(torch.zeros(members, four_h))

    def step(self, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One step for every member's batch: ``x (S, n, I)``, ``h, c (S, n, H)`` → ``(h_t, C_t)``."""
        bias = (self.bias_ih + self.bias_hh).unsqueeze(1)
        gates = torch.baddbmm(torch.baddbmm(bias, x, self.weight_ih.transpose(1, 2)), h, self.weight_hh.transpose(1, 2))
        gi, gf, gc, go = gates.chunk(4, dim=-1)
        i = torch.sigmoid(gi)  # Eq. 12: input gate
        f = torch.sigmoid(gf)  # Eq. 13: forget gate
        o = torch.sigmoid(go)  # Eq. 14: output gate
        c_tilde = torch.tanh(gc)  # Eq. 15: candidate memory
        c = f * c + i * c_tilde  # Eq. 16: C_t = f_t ⊙ C_{t-1} + i_t ⊙ C̃_t (the paper's "C_t ⊙ C_{t-1}" means f_t)
        return o * torch.tanh(c), c  # Eq. 17: h_t = o_t ⊙ tanh(C_t)

    def replay(self, x: torch.Tensor, h0: torch.Tensor, c0: torch.Tensor, keep: torch.Tensor | None) -> torch.Tensor:
        """Hidden states ``(L, S, B, H)`` of sequences ``x (L, S, B, I)`` from ``h0, c0 (S, B, H)``.

        ``keep (L, S, B)``: 0 where the state is zeroed before the step (an episode start), replayed
        by :func:`masked_lstm`; ``None``: no resets inside any sequence, replayed by ``torch.lstm``
        per member. No gradient flows to the stored states (truncated BPTT).
        """
        h0, c0 = h0.detach(), c0.detach()
        if keep is not None:
            return masked_lstm(self, x, (h0, c0), keep)
        return torch.stack([self._kernel(x[:, s], h0[s], c0[s], s) for s in range(self.members)], dim=1)

    def _kernel(self, x: torch.Tensor, h0: torch.Tensor, c0: torch.Tensor, s: int) -> torch.Tensor:
        """Member ``s`` over ``x (L, B, I)`` by ``torch.lstm`` (``nn.LSTM``'s kernel), its weights only."""
        weights = (self.weight_ih[s], self.weight_hh[s], self.bias_ih[s], self.bias_hh[s])
        return torch.lstm(x.contiguous(), (h0.unsqueeze(0), c0.unsqueeze(0)), weights, True, 1, 0.0,
                          self.training, False, False)[0]


def masked_lstm(lstm: MemberLSTM, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor], keep: torch.Tensor
                ) -> torch.Tensor:
    """Run ``lstm``'s members over ``x (L, S, B, I)`` from ``state``, zeroing it where ``keep`` is 0.

    Parameters
    ----------
    lstm
        Holds the weights.
    x
        Inputs, time-major, one block of B sequences per member.
    state
        ``(h0, c0)``, each ``(S, B, H)``: the state before step 0.
    keep
        ``(L, S, B)`` float, 0 where the state is reset to zero before the step (an episode start).

    Returns
    -------
    torch.Tensor
        ``(L, S, B, H)`` hidden states h_t.
    """
    return _MaskedLSTM.apply(x, state[0].detach(), state[1].detach(), keep.unsqueeze(-1), lstm.weight_ih,
                             lstm.weight_hh, lstm.bias_ih + lstm.bias_hh)
