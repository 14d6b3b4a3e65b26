"""The recurrent replay's LSTM on this CPU: tanh against 2σ(2z) − 1, and one forward + backward.

``masked_lstm`` computes both tanh of Eq. 15 and 17 through one sigmoid each, tanh(z) =
2σ(2z) − 1 (the doubling folded into the weights and a doubled cell state, so each tanh
costs a sigmoid and one fused multiply-add). This prints, in CPU seconds of one thread
(``time.process_time``, so a shared machine disturbs it less than wall time):

* G elements/s of ``torch.tanh``, ``torch.sigmoid`` and the sigmoid form (sigmoid, then
  ``torch.add(−1, s, alpha=2)``) at the LSTM's per-step sizes (B × 128 for B = 8, 64, 256) —
  the sigmoid form is the faster one where its ratio is above 1;
* milliseconds per ``masked_lstm`` forward + backward at the replay's sizes (L steps × B
  sequences, 90 inputs, 128 units) beside ``torch.nn.LSTM``'s (oneDNN) on the same inputs
  (no resets, which ``nn.LSTM`` cannot do).

Figures go to ``benchmarks/results/bench_lstm.json`` with the machine record of ``machine.py`` (commit,
date, CPU model, cores, load, torch).

Usage::

    .venv/bin/python benchmarks/bench_lstm.py
"""

from __future__ import annotations

import time

import torch
from machine import describe, machine, results_path, write_results

from unav_core.agents.lstm import MemberLSTM, masked_lstm

RESULTS = results_path("bench_lstm")
N_IN, HIDDEN = 90, 128  # the Curriculum LSTM-PPO core: x_t of Eq. 11 and the LSTM width


def cpu_seconds_per_call(fn, *, repeats: int, rounds: int = 10) -> float:
    """Fastest round's mean CPU time of ``fn()`` over ``repeats`` calls, after one warm-up call."""
    fn()
    best = float("inf")
    for _ in range(rounds):
        t0 = time.process_time()
        for _ in range(repeats):
            fn()
        best = min(best, (time.process_time() - t0) / repeats)
    return best


def activation_probe(batch: int) -> dict[str, float]:
    """G elements/s of tanh, sigmoid and 2σ(z') − 1 on a ``(batch, HIDDEN)`` tensor (z' = 2z precomputed,
    as ``masked_lstm`` has it)."""
    z, out, minus_one = torch.randn(batch, HIDDEN), torch.empty(batch, HIDDEN), torch.tensor(-1.0)

    def via_sigmoid():
        torch.add(minus_one, torch.sigmoid(z, out=out), alpha=2, out=out)

    n = batch * HIDDEN
    rates = {name: n / cpu_seconds_per_call(fn, repeats=200) / 1e9 for name, fn in
             (("tanh", lambda: torch.tanh(z, out=out)), ("sigmoid", lambda: torch.sigmoid(z, out=out)),
              ("2sigmoid-1", via_sigmoid))}
    rates["ratio_2sigmoid-1_over_tanh"] = rates["2sigmoid-1"] / rates["tanh"]
    return rates


def lstm_probe(steps: int, batch: int) -> dict[str, float]:
    """Milliseconds per forward + backward of ``masked_lstm`` and of ``nn.LSTM`` on ``(steps, batch)``."""
    gen = torch.Generator().manual_seed(0)
    lstm, member = torch.nn.LSTM(N_IN, HIDDEN), MemberLSTM(1, N_IN, HIDDEN)  # a learner: a population of one
    x = torch.randn(steps, batch, N_IN, generator=gen, requires_grad=True)
    h0 = (torch.randn(batch, HIDDEN, generator=gen), torch.randn(batch, HIDDEN, generator=gen))
    keep = torch.ones(steps, 1, batch)
    return {"masked_lstm_ms": 1e3 * cpu_seconds_per_call(
                lambda: masked_lstm(member, x.unsqueeze(1), (h0[0][None], h0[1][None]), keep).sum().backward(),
                repeats=10),
            "torch_nn_lstm_ms": 1e3 * cpu_seconds_per_call(
                lambda: lstm(x, (h0[0][None], h0[1][None]))[0].sum().backward(), repeats=10)}


def main() -> None:
    torch.set_num_threads(1)
    info = machine()
    print(describe(info), flush=True)
    results = {**info, "activation_gelems": {}, "lstm_forward_backward": {}}
    for batch in (8, 64, 256):
        r = results["activation_gelems"][f"{batch}x{HIDDEN}"] = activation_probe(batch)
        print(f"{batch:4d} x {HIDDEN}: tanh {r['tanh']:.2f}, sigmoid {r['sigmoid']:.2f}, 2σ(2z) − 1 "
              f"{r['2sigmoid-1']:.2f} G elements/s ({r['ratio_2sigmoid-1_over_tanh']:.2f}x tanh)", flush=True)
    for steps, batch in ((8, 8), (8, 64), (32, 64)):
        r = results["lstm_forward_backward"][f"L{steps}xB{batch}"] = lstm_probe(steps, batch)
        print(f"L = {steps:2d}, B = {batch:2d}: masked_lstm {r['masked_lstm_ms']:.2f} ms, nn.LSTM "
              f"{r['torch_nn_lstm_ms']:.2f} ms per forward + backward (CPU time, 1 thread)", flush=True)
    write_results(RESULTS, results)
    print(f"figures in {RESULTS}")


if __name__ == "__main__":
    main()
