"""Discrete SAC: masked expectations and target entropy against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from unav_core.agents.nets import masked_logits
from unav_core.agents.sac import SACConfig, actor_loss, alpha_loss, soft_target, target_entropy

# One next state with actions 0, 1 valid and 2 invalid; π = (0.25, 0.75, 0).
MASK = torch.tensor([[1.0, 1.0, 0.0]])
LOGITS = masked_logits(torch.tensor([[0.0, float(np.log(3.0)), 9.0]]), MASK)
H = -(0.25 * np.log(0.25) + 0.75 * np.log(0.75))  # 0.5623
Q1 = torch.tensor([[2.0, 4.0, 100.0]])
Q2 = torch.tensor([[3.0, 1.0, -100.0]])  # min Q over the valid actions = (2, 1)


def test_soft_target_is_the_masked_expectation():
    # V(s') = 0.25·(2 − 0.5 ln 0.25) + 0.75·(1 − 0.5 ln 0.75) = 1.25 + 0.5·H; y = 1 + 0.9·V
    y = soft_target(torch.tensor([1.0]), torch.tensor([0.0]), LOGITS, Q1, Q2, alpha=0.5, gamma=0.9)
    torch.testing.assert_close(y, torch.tensor([1 + 0.9 * (1.25 + 0.5 * H)], dtype=torch.float32))
    y_term = soft_target(torch.tensor([1.0]), torch.tensor([1.0]), LOGITS, Q1, Q2, alpha=0.5, gamma=0.9)
    torch.testing.assert_close(y_term, torch.tensor([1.0]))
    # Q-values of the invalid action never enter the expectation.
    other = soft_target(torch.tensor([1.0]), torch.tensor([0.0]), LOGITS, Q1 + torch.tensor([0, 0, 1e6]),
                        Q2 - torch.tensor([0, 0, 1e6]), alpha=0.5, gamma=0.9)
    torch.testing.assert_close(other, y)


def test_actor_loss_is_the_masked_expectation():
    loss = actor_loss(LOGITS, Q1, Q2, alpha=0.5)
    torch.testing.assert_close(loss, torch.tensor(-0.5 * H - 1.25, dtype=torch.float32))


def test_target_entropy_counts_valid_actions_per_state():
    mask = torch.tensor([[1.0, 1.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0], [1.0, 1.0, 1.0, 1.0]])
    torch.testing.assert_close(target_entropy(mask, 0.5),
                               torch.tensor([0.5 * np.log(3), 0.0, 0.5 * np.log(4)], dtype=torch.float32))


@pytest.mark.parametrize(("logit", "rises"), [(8.0, True), (0.0, False)])
def test_temperature_rises_below_target_entropy_and_falls_above(logit, rises):
    # Two valid actions, target 0.5·ln 2: a near-deterministic policy is below it, a uniform one above.
    log_alpha = torch.tensor(0.0, requires_grad=True)
    logits = masked_logits(torch.tensor([[logit, 0.0, 0.0]]), MASK)
    alpha_loss(log_alpha, logits, MASK, scale=0.5).backward()
    assert (float(log_alpha.grad) < 0) == rises  # gradient descent raises α when the gradient is negative


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="target_entropy_scale"):
        SACConfig(target_entropy_scale=1.5)
    with pytest.raises(ValueError, match="batch_size"):
        SACConfig(batch_size=0)


def test_twin_critic_ensemble_equals_two_separate_networks():
    from unav_core.agents.nets import GoalConditionedMLP, NetConfig, ObsShapes

    shapes, cfg = ObsShapes(n_slots=3, road_features=4, ego_features=2, goal_features=2), NetConfig(8, 10, 4, 12)
    torch.manual_seed(0)
    twin = GoalConditionedMLP(shapes, cfg, shapes.n_actions, out_std=1.0, members=2)
    with torch.no_grad():
        for p in twin.parameters():
            p.add_(torch.randn_like(p) * 0.1)  # non-zero biases
    gen = torch.Generator().manual_seed(1)
    obs = {"roads": torch.randn(5, 3, 4, generator=gen), "ego": torch.randn(5, 2, generator=gen),
           "goal": torch.randn(5, 2, generator=gen), "action_mask": torch.ones(5, 4)}
    q = twin(obs)
    assert q.shape == (2, 5, shapes.n_actions)
    for j in range(2):
        single = GoalConditionedMLP(shapes, cfg, shapes.n_actions, out_std=1.0)
        with torch.no_grad():
            for (name, p), (twin_name, tp) in zip(single.named_parameters(), twin.named_parameters()):
                assert name == twin_name
                p.copy_(tp[j].T if name.endswith("weight") else tp[j, 0])
        torch.testing.assert_close(q[j], single(obs), atol=1e-6, rtol=1e-6)
    assert not torch.allclose(q[0], q[1])  # independently initialised members
