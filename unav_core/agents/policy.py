"""What evaluation needs of anything that drives (:class:`Policy`); the trained PPO network as one."""

from __future__ import annotations

import copy
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from .nets import ActorCritic, sample_actions, to_tensors


@runtime_checkable
class Policy(Protocol):
    """A driving policy over a batched env.

    Evaluation loop: ``reset(n)`` once, then per step ``a = act(obs, env)``,
    ``obs, r, term, trunc, info = env.step(a)``, ``observe(r, term, trunc)``. ``env`` gives
    planners their :class:`~unav_core.env.protocols.PlannerView`; learned policies ignore it.
    """

    def reset(self, num_envs: int) -> None:
        """Start fresh episodes in ``num_envs`` envs."""
        ...

    def act(self, obs: dict[str, np.ndarray], env: Any = None) -> np.ndarray:
        """``(N,)`` int actions, valid under ``obs["action_mask"]``."""
        ...

    def observe(self, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray) -> None:
        """The step's outcome (recurrent policies reset their state where episodes ended)."""
        ...


class PPOPolicy:
    """Acts with a trained :class:`ActorCritic`; carries its LSTM state across calls.

    Evaluation loop: ``reset(n)`` once, then per step ``a = act(obs, env)``,
    ``obs, r, term, trunc, info = env.step(a)``, ``observe(r, term, trunc)`` (the LSTM input
    needs r_{t-1}, and its state is reset where an episode ended).
    """

    def __init__(self, net: ActorCritic, *, greedy: bool = False, seed: int = 0, reward_scale: float = 1.0):
        if net.members != 1:
            raise ValueError(f"PPOPolicy drives one network, this one has {net.members} members: take one "
                             "with population.member_slice")
        self.net = copy.deepcopy(net).eval()
        self.greedy, self.reward_scale = greedy, reward_scale
        self.generator = torch.Generator().manual_seed(seed)
        self._n = 0

    def reset(self, num_envs: int) -> None:
        """Start fresh episodes in all ``num_envs`` envs."""
        self._n = num_envs
        self._state = self.net.initial_state(num_envs)  # (1, n, H): the network's one member
        self._prev_action = torch.full((1, num_envs), -1, dtype=torch.int64)
        self._prev_reward = torch.zeros(1, num_envs)

    def act(self, obs: dict[str, np.ndarray], env: Any = None) -> np.ndarray:
        """Actions for all envs: sampled from, or the mode of, softmax over the valid actions."""
        n = obs["action_mask"].shape[0]
        if n != self._n:
            self.reset(n)
        with torch.no_grad():
            member_obs = {k: v.unsqueeze(0) for k, v in to_tensors(obs).items()}
            logits, _, self._state = self.net.step(member_obs, self._prev_action, self._prev_reward, self._state)
            action = logits[0].argmax(-1) if self.greedy else sample_actions(logits[0], self.generator)
        self._last_action = action
        return action.numpy()

    def observe(self, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray) -> None:
        """Feed back the step's reward; zero the state where episodes ended."""
        keep = torch.from_numpy(~np.logical_or(terminated, truncated)).unsqueeze(0)
        self._state = tuple(s * keep.unsqueeze(-1) for s in self._state)
        self._prev_action = torch.where(keep, self._last_action, -1)
        r = torch.as_tensor(reward, dtype=torch.float32) * self.reward_scale  # as in training
        self._prev_reward = torch.where(keep, r, 0.0)
