"""The hand-written LSTM (tanh through sigmoid, doubled cell state, a member axis) against ``nn.LSTMCell``'s
arithmetic (``torch.lstm_cell``) per member, forward and backward; the one-step and kernel paths too."""

from __future__ import annotations

import pytest
import torch

from unav_core.agents.lstm import MemberLSTM, masked_lstm


def _cell_loop(lstm: MemberLSTM, x, h0, keep):
    """``nn.LSTMCell``'s kernel with each member's own weights, step by step, the state zeroed where
    ``keep`` is 0: ``x (L, S, B, I)`` → ``(L, S, B, H)``."""
    members = []
    for s in range(lstm.members):
        weights = (lstm.weight_ih[s], lstm.weight_hh[s], lstm.bias_ih[s], lstm.bias_hh[s])
        h, c = h0[0][s], h0[1][s]
        out = []
        for t in range(x.shape[0]):
            k = keep[t, s, :, None]
            h, c = torch.lstm_cell(x[t, s], (h * k, c * k), *weights)
            out.append(h)
        members.append(torch.stack(out))
    return torch.stack(members, dim=1)


def _perturbed(members: int, n_in: int, hidden: int, scale: float, gen: torch.Generator) -> MemberLSTM:
    lstm = MemberLSTM(members, n_in, hidden)
    with torch.no_grad():  # large weights (scale 4) drive gates and tanh into saturation; biases non-zero
        for p in lstm.parameters():
            p.mul_(scale).add_(torch.randn(p.shape, generator=gen) * 0.3 * scale)
    return lstm


@pytest.mark.parametrize(("S", "L", "B", "n_in", "hidden", "scale"), [(1, 7, 5, 6, 12, 1.0), (1, 8, 64, 90, 128, 1.0),
                                                                       (3, 9, 3, 4, 8, 4.0), (2, 8, 8, 90, 128, 1.0)])
def test_masked_lstm_equals_lstm_cell_forward_and_every_gradient(S, L, B, n_in, hidden, scale):
    gen = torch.Generator().manual_seed(L * B + S)
    torch.manual_seed(L * B)
    lstm = _perturbed(S, n_in, hidden, scale, gen)
    x = (torch.randn(L, S, B, n_in, generator=gen) * 2).requires_grad_()
    keep = (torch.rand(L, S, B, generator=gen) > 0.25).float()
    keep[0] = 1.0
    h0 = (torch.randn(S, B, hidden, generator=gen), torch.randn(S, B, hidden, generator=gen) * 3)
    weights = torch.randn(L, S, B, hidden, generator=gen)  # a loss that weighs every h_t differently
    params = [x, *lstm.parameters()]

    ours = masked_lstm(lstm, x, h0, keep)
    ref = _cell_loop(lstm, x, h0, keep)
    grads = torch.autograd.grad((ours * weights).sum(), params)
    ref_grads = torch.autograd.grad((ref * weights).sum(), params)

    torch.testing.assert_close(ours, ref, atol=1e-5, rtol=1e-5)
    for name, g, g_ref in zip(["x", *(n for n, _ in lstm.named_parameters())], grads, ref_grads):
        torch.testing.assert_close(g, g_ref, atol=1e-5, rtol=1e-5, msg=f"gradient of {name}")
        assert float(g.abs().max()) > 0, name


def test_a_member_of_the_masked_lstm_gets_only_its_own_gradient():
    gen = torch.Generator().manual_seed(0)
    lstm = _perturbed(3, 4, 5, 1.0, gen)
    x, keep = torch.randn(6, 3, 2, 4, generator=gen), torch.ones(6, 3, 2)
    h0 = (torch.randn(3, 2, 5, generator=gen), torch.randn(3, 2, 5, generator=gen))
    grads = torch.autograd.grad(masked_lstm(lstm, x, h0, keep)[:, 1].sum(), list(lstm.parameters()))
    for g in grads:  # a loss on member 1's outputs moves member 1's weights only
        assert float(g[1].abs().max()) > 0 and not g[0].any() and not g[2].any()


def test_step_and_kernel_replay_equal_the_masked_replay():
    gen = torch.Generator().manual_seed(1)
    lstm = _perturbed(2, 4, 6, 1.0, gen)
    x = torch.randn(5, 2, 3, 4, generator=gen)
    h0 = (torch.randn(2, 3, 6, generator=gen), torch.randn(2, 3, 6, generator=gen))
    masked = masked_lstm(lstm, x, h0, torch.ones(5, 2, 3))
    torch.testing.assert_close(lstm.replay(x, *h0, None), masked, atol=1e-5, rtol=1e-5)  # torch.lstm per member
    h, c = h0
    for t in range(5):  # acting: one step at a time
        h, c = lstm.step(x[t], h, c)
        torch.testing.assert_close(h, masked[t], atol=1e-5, rtol=1e-5)


def test_masked_lstm_resets_the_state_exactly_where_keep_is_zero():
    torch.manual_seed(0)
    lstm = MemberLSTM(1, 3, 4)
    x = torch.randn(6, 1, 2, 3)
    keep = torch.ones(6, 1, 2)
    keep[2, 0, 0] = 0.0  # sequence 0 starts an episode at step 2; sequence 1 never resets
    h0 = (torch.randn(1, 2, 4), torch.randn(1, 2, 4))
    with torch.no_grad():
        out = masked_lstm(lstm, x, h0, keep)
        out_other = masked_lstm(lstm, x, (h0[0] + 1.0, h0[1] - 1.0), keep)
        from_zero = lstm.replay(x[2:, :, :1], torch.zeros(1, 1, 4), torch.zeros(1, 1, 4), None)
        carried = lstm.replay(x[:, :, 1:], h0[0][:, 1:], h0[1][:, 1:], None)
    torch.testing.assert_close(out[2:, :, :1], from_zero, atol=1e-6, rtol=1e-6)  # as a fresh nn.LSTM-kernel run
    torch.testing.assert_close(out[:, :, 1:], carried, atol=1e-6, rtol=1e-6)
    changed = (out_other - out).abs().amax(-1) > 1e-6
    assert changed[:, 0, 0].tolist() == [True, True, False, False, False, False]
    assert bool(changed[:, 0, 1].all())


def test_masked_lstm_leaves_its_inputs_unchanged():
    torch.manual_seed(0)
    lstm = MemberLSTM(2, 3, 4)
    x, keep = torch.randn(5, 2, 2, 3), torch.ones(5, 2, 2)
    h0 = (torch.randn(2, 2, 4), torch.randn(2, 2, 4))
    before = [t.clone() for t in (x, *h0, *lstm.parameters())]
    with torch.no_grad():
        masked_lstm(lstm, x, h0, keep)
    for b, a in zip(before, (x, *h0, *lstm.parameters())):
        assert torch.equal(a, b)  # the doubled g weights and cell state are copies
