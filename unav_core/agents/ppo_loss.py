"""The arithmetic of PPO: GAE (Eq. 21–22) and the clipped loss (Eq. 20, 23–26).

:func:`ppo_loss` reduces over the last axis, so a minibatch of a population, ``(S, M)`` per input
(member ``s``'s M transitions), gives each member's own loss terms ``(S,)``; a flat ``(M,)``
minibatch gives scalars.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


def gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, next_value: torch.Tensor, *,
        gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation over a ``(T, N)`` rollout; returns ``(A_t, R̂_t)``.

    ``dones[t]`` is 1 where the episode ended at step t (terminated, or at the step limit,
    which is terminal for the learner: see the module docstring); ``next_value`` is V(s_T) of the state after
    the rollout. The paper's Eq. 21–22 are the standard GAE of Schulman et al. (2016),
    written here in its recursive form: the sum over l of (γλ)^l δ_{t+l}.
    """
    T = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    last = torch.zeros_like(next_value)
    for t in reversed(range(T)):
        v_next = next_value if t == T - 1 else values[t + 1]
        nonterminal = 1.0 - dones[t]
        delta = rewards[t] + gamma * v_next * nonterminal - values[t]  # Eq. 21: δ_t = R_t + γV(s_{t+1}) − V(s_t)
        last = delta + gamma * lam * nonterminal * last  # Eq. 22: A_t = Σ_l (γλ)^l δ_{t+l}
        advantages[t] = last
    return advantages, advantages + values  # R̂_t = A_t + V(s_t), the value target of Eq. 24


@dataclass(frozen=True)
class PPOLoss:
    """The terms of Eq. 26 for one minibatch (tensors, one value per member of a population's
    minibatch; ``total`` carries the graph)."""

    total: torch.Tensor
    policy: torch.Tensor
    value: torch.Tensor
    entropy: torch.Tensor
    approx_kl: torch.Tensor
    clip_fraction: torch.Tensor


def ppo_loss(new_logp: torch.Tensor, old_logp: torch.Tensor, advantages: torch.Tensor, values: torch.Tensor,
             returns: torch.Tensor, entropy: torch.Tensor, *, clip_coef: float, vf_coef: float,
             ent_coef: float) -> PPOLoss:
    """PPO loss terms (Eq. 20, 23–26), means over the last axis (the minibatch's transitions)."""
    log_ratio = new_logp - old_logp
    ratio = log_ratio.exp()  # Eq. 20: r_t(θ) = π_θ(a_t|s_t,g) / π_θold(a_t|s_t,g)
    l_policy = torch.min(ratio * advantages,
                         torch.clamp(ratio, 1 - clip_coef, 1 + clip_coef) * advantages).mean(-1)  # Eq. 23
    l_value = ((values - returns) ** 2).mean(-1)  # Eq. 24: E[(V_θ(s_t,g) − R̂_t)²]
    l_entropy = -entropy.mean(-1)  # Eq. 25: −E[H(π_θ(·|s_t,g))]
    total = -l_policy + vf_coef * l_value + ent_coef * l_entropy  # Eq. 26
    with torch.no_grad():
        approx_kl = ((ratio - 1) - log_ratio).mean(-1)  # Schulman's low-variance KL estimator
        clip_fraction = ((ratio - 1).abs() > clip_coef).float().mean(-1)
    return PPOLoss(total, l_policy, l_value, l_entropy, approx_kl, clip_fraction)
