"""Populations: several independent learners of one shape held as one batched learner.

A population of S *members* (e.g. the five seeds of one configuration and city) keeps every
member's parameters on a leading member axis (:class:`~unav_core.agents.nets.EnsembleLinear`
layers), so one batched matrix product serves all members where S separate learners would
pay S times the per-operation cost that dominates these small networks on a CPU. The members
never interact: each loss is a sum of per-member terms over disjoint parameters, so each
member's gradient, and its Adam step (an elementwise update), is the one it would get alone.

Member ``m`` is initialised exactly as a learner of its own seed would be: its modules are
built under ``torch.manual_seed(seed_m)`` and then stacked (:func:`stack_members`).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn


def member_seeds(seed: int | Sequence[int]) -> tuple[int, ...]:
    """The members' seeds: one int is a population of one.

    Raises
    ------
    ValueError
        If no seed is given or a seed repeats (two members would be the same run).
    """
    seeds = (int(seed),) if isinstance(seed, int | np.integer) else tuple(int(s) for s in seed)
    if not seeds:
        raise ValueError("a population needs at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"population seeds must differ, got {seeds}")
    return seeds


def stack_members(modules: Sequence[nn.Module]) -> nn.Module:
    """One module holding ``modules``' parameters concatenated on their member axis.

    Every module must have the same architecture with member-axis parameters (built with
    ``members=k``); the result has ``members = Σ k`` and computes, for member ``j``, what
    the module it came from computes.

    Raises
    ------
    ValueError
        If the modules' parameter names or shapes (beyond the member axis) differ.
    """
    first = modules[0]
    names = [n for n, _ in first.named_parameters()]
    stacked = copy.deepcopy(first)
    for module in modules[1:]:
        other = dict(module.named_parameters())
        if list(other) != names:
            raise ValueError("stack_members: the modules have different parameters")
    for name, param in stacked.named_parameters():
        parts = [dict(m.named_parameters())[name].detach() for m in modules]
        if any(p.shape[1:] != parts[0].shape[1:] for p in parts):
            raise ValueError(f"stack_members: parameter {name!r} has different shapes across members")
        param.data = torch.cat(parts, dim=0)
    _set_members(stacked, sum(int(m.members) for m in modules))
    return stacked


def member_slice(module: nn.Module, start: int, stop: int) -> nn.Module:
    """A copy of members ``start:stop`` of a stacked ``module`` (parameters cloned)."""
    part = copy.deepcopy(module)
    for param in part.parameters():
        param.data = param.data[start:stop].clone()
    _set_members(part, stop - start)
    return part


def _set_members(module: nn.Module, members: int) -> None:
    """Record ``members`` on ``module`` and every submodule that counts its members (e.g. the LSTM core)."""
    for sub in module.modules():
        if hasattr(sub, "members"):
            sub.members = members


def by_member(x: torch.Tensor, members: int) -> torch.Tensor:
    """View rows ``(S·N, ...)`` laid out member by member as ``(S, N, ...)``."""
    return x.view(members, x.shape[0] // members, *x.shape[1:])


def check_member(m: int, members: int) -> None:
    """Raise ``ValueError`` unless ``m`` is one of ``members`` members."""
    if not 0 <= m < members:
        raise ValueError(f"member must be in [0, {members}), got {m}")


def module_rows(module: nn.Module, start: int, stop: int) -> dict[str, torch.Tensor]:
    """Rows ``start:stop`` of the member axis of every tensor in a stacked ``module``'s state dict (cloned)."""
    return {name: t[start:stop].clone() for name, t in module.state_dict().items()}


class MemberAxis:
    """What a population learner (PPO, SAC) offers about its members beyond its own checkpoint: member
    ``m`` as a learner of its own, and the member axis of the acting state both keep (the observation
    the env last returned, ``(N, ...)`` per field, member ``m``'s rows ``m·N/S .. (m+1)·N/S − 1``).

    A subclass has ``observation_space``, ``num_envs``, ``config``, ``seeds``, ``members`` and a
    :meth:`member_state_dict` that :meth:`load_state_dict` of a solo learner reads.
    """

    observation_space: Any
    num_envs: int
    config: Any
    seeds: tuple[int, ...]
    members: int
    _obs: dict[str, np.ndarray] | None

    def member(self, m: int):
        """Member ``m`` as a learner of its own (population of one) in exactly its current state:
        continuing it alone continues that member."""
        solo = type(self)(self.observation_space, self.num_envs // self.members, config=self.config,
                          seed=self.seeds[m])
        solo.load_state_dict(self.member_state_dict(m))
        return solo

    def _member_obs(self, m: int) -> dict[str, np.ndarray] | None:
        """Member ``m``'s rows of the last observation (``None`` before :meth:`start`)."""
        n = self.num_envs // self.members
        return None if self._obs is None else {k: v[m * n:(m + 1) * n].copy() for k, v in self._obs.items()}

    def _check_member_states(self, states: Sequence[dict[str, Any]]) -> None:
        if len(states) != self.members:
            raise ValueError(f"got {len(states)} member states for a population of {self.members}")


def stack_observations(states: Sequence[dict[str, Any]]) -> dict[str, np.ndarray] | None:
    """The members' ``"obs"`` entries (their solo checkpoints') as the population's, in member order."""
    if states[0]["obs"] is None:
        return None
    return {k: np.concatenate([s["obs"][k] for s in states]) for k in states[0]["obs"]}
