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


def episode_gae(rewards: torch.Tensor, values: torch.Tensor, valid: torch.Tensor, *, gamma: float,
                lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """GAE over whole episodes, one per row of ``(S, T)`` inputs; returns ``(A_t, R̂_t)`` (0 past an episode).

    Row s holds one episode in its first T_s steps (``valid``), which ends at its last step (terminal, or
    the step limit: no bootstrap, as in :func:`gae`). Eq. 22 as one matrix product:
    A_t = Σ_{t' ≥ t} (γλ)^(t'−t) δ_t', with δ_t = R_t + γV(s_{t+1}) − V(s_t) (Eq. 21) and V = 0 after the
    last step.
    """
    valid = valid.to(values.dtype)
    v = values * valid
    v_next = torch.cat([v[:, 1:], torch.zeros_like(v[:, :1])], dim=1)  # V(s_{t+1}), 0 after the episode's end
    delta = (rewards + gamma * v_next - v) * valid  # Eq. 21
    t = torch.arange(rewards.shape[-1])
    ahead = t.unsqueeze(0) - t.unsqueeze(1)  # [t, t'] = t' − t
    discount = torch.where(ahead >= 0, torch.pow(gamma * lam, ahead.clamp(min=0).to(values.dtype)), 0.0)
    advantages = delta @ discount.T  # Eq. 22: A_t = Σ_l (γλ)^l δ_{t+l}
    return advantages, (advantages + v) * valid  # R̂_t = A_t + V(s_t), the value target of Eq. 24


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
             ent_coef: float, weights: torch.Tensor | None = None) -> PPOLoss:
    """PPO loss terms (Eq. 20, 23–26), means over the last axis (the minibatch's transitions; with 0/1
    ``weights``, over the transitions weighted 1: a population's minibatches of unequal sizes, padded)."""

    def mean(x: torch.Tensor) -> torch.Tensor:
        return x.mean(-1) if weights is None else (x * weights).sum(-1) / weights.sum(-1).clamp(min=1.0)

    log_ratio = new_logp - old_logp
    ratio = log_ratio.exp()  # Eq. 20: r_t(θ) = π_θ(a_t|s_t,g) / π_θold(a_t|s_t,g)
    l_policy = mean(torch.min(ratio * advantages,
                         torch.clamp(ratio, 1 - clip_coef, 1 + clip_coef) * advantages))  # Eq. 23
    l_value = mean((values - returns) ** 2)  # Eq. 24: E[(V_θ(s_t,g) − R̂_t)²]
    l_entropy = -mean(entropy)  # Eq. 25: −E[H(π_θ(·|s_t,g))]
    total = -l_policy + vf_coef * l_value + ent_coef * l_entropy  # Eq. 26
    with torch.no_grad():
        approx_kl = mean((ratio - 1) - log_ratio)  # Schulman's low-variance KL estimator
        clip_fraction = mean(((ratio - 1).abs() > clip_coef).float())
    return PPOLoss(total, l_policy, l_value, l_entropy, approx_kl, clip_fraction)
