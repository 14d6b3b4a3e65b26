"""The hand-written LSTM (tanh through sigmoid, doubled cell state) against ``nn.LSTMCell``, forward and backward."""

from __future__ import annotations

import pytest
import torch

from unav_core.agents.nets import masked_lstm


def _cell_loop(lstm: torch.nn.LSTM, x, h0, keep):
    """``nn.LSTMCell`` with the LSTM's own weights, step by step, the state zeroed where ``keep`` is 0."""
    cell = torch.nn.LSTMCell(lstm.input_size, lstm.hidden_size)
    for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
        setattr(cell, name, getattr(lstm, f"{name}_l0"))  # the same Parameter objects: gradients reach them
    h, c = h0
    out = []
    for t in range(x.shape[0]):
        h, c = cell(x[t], (h * keep[t, :, None], c * keep[t, :, None]))
        out.append(h)
    return torch.stack(out)


@pytest.mark.parametrize(("L", "B", "n_in", "hidden", "scale"), [(7, 5, 6, 12, 1.0), (8, 64, 90, 128, 1.0),
                                                                  (9, 3, 4, 8, 4.0)])
def test_masked_lstm_equals_lstm_cell_forward_and_every_gradient(L, B, n_in, hidden, scale):
    gen = torch.Generator().manual_seed(L * B)
    torch.manual_seed(L * B)
    lstm = torch.nn.LSTM(n_in, hidden)
    with torch.no_grad():  # large weights (scale 4) drive gates and tanh into saturation
        for p in lstm.parameters():
            p.mul_(scale).add_(torch.randn(p.shape, generator=gen) * 0.3 * scale)
    x = (torch.randn(L, B, n_in, generator=gen) * 2).requires_grad_()
    keep = (torch.rand(L, B, generator=gen) > 0.25).float()
    keep[0] = 1.0
    h0 = (torch.randn(B, hidden, generator=gen), torch.randn(B, hidden, generator=gen) * 3)
    weights = torch.randn(L, B, hidden, generator=gen)  # a loss that weighs every h_t differently
    params = [x, *lstm.parameters()]

    ours = masked_lstm(lstm, x, h0, keep)
    ref = _cell_loop(lstm, x, h0, keep)
    grads = torch.autograd.grad((ours * weights).sum(), params)
    ref_grads = torch.autograd.grad((ref * weights).sum(), params)

    torch.testing.assert_close(ours, ref, atol=1e-5, rtol=1e-5)
    for name, g, g_ref in zip(["x", *(n for n, _ in lstm.named_parameters())], grads, ref_grads):
        torch.testing.assert_close(g, g_ref, atol=1e-5, rtol=1e-5, msg=f"gradient of {name}")
        assert float(g.abs().max()) > 0, name


def test_masked_lstm_leaves_its_inputs_unchanged():
    torch.manual_seed(0)
    lstm = torch.nn.LSTM(3, 4)
    x, keep = torch.randn(5, 2, 3), torch.ones(5, 2)
    h0 = (torch.randn(2, 4), torch.randn(2, 4))
    before = [t.clone() for t in (x, *h0, *lstm.parameters())]
    with torch.no_grad():
        masked_lstm(lstm, x, h0, keep)
    for b, a in zip(before, (x, *h0, *lstm.parameters())):
        assert torch.equal(a, b)  # the doubled g weights and cell state are copies
