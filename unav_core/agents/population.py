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
    stacked.members = sum(int(m.members) for m in modules)
    return stacked


def member_slice(module: nn.Module, start: int, stop: int) -> nn.Module:
    """A copy of members ``start:stop`` of a stacked ``module`` (parameters cloned)."""
    part = copy.deepcopy(module)
    for param in part.parameters():
        param.data = param.data[start:stop].clone()
    part.members = stop - start
    return part


def by_member(x: torch.Tensor, members: int) -> torch.Tensor:
    """View rows ``(S·N, ...)`` laid out member by member as ``(S, N, ...)``."""
    return x.view(members, x.shape[0] // members, *x.shape[1:])


def member_flat(flat: torch.Tensor, params: Sequence[torch.Tensor], start: int, stop: int) -> torch.Tensor:
    """Members ``start:stop`` of a flat buffer laid out as ``params`` (e.g. Adam's moments of a
    :class:`~unav_core.agents.optim.FlatAdam` over stacked parameters), as a flat buffer of theirs."""
    parts, offset = [], 0
    for p in params:
        parts.append(flat[offset:offset + p.numel()].view(p.shape)[start:stop].reshape(-1))
        offset += p.numel()
    return torch.cat(parts)


def stack_flats(flats: Sequence[torch.Tensor], params: Sequence[torch.Tensor]) -> torch.Tensor:
    """The inverse of :func:`member_flat`: one flat buffer laid out as the stacked ``params`` from
    the members' own flat buffers (each laid out as its share of every parameter, in order)."""
    members = len(flats)
    parts, offsets = [], [0] * members
    for p in params:
        share = p.numel() // members
        for m, flat in enumerate(flats):
            parts.append(flat[offsets[m]:offsets[m] + share])
            offsets[m] += share
    return torch.cat(parts)


MOMENTS = ("exp_avg", "exp_avg_sq")
"""The flat buffers of a :class:`~unav_core.agents.optim.FlatAdam` that hold one value per parameter entry."""


def check_member(m: int, members: int) -> None:
    """Raise ``ValueError`` unless ``m`` is one of ``members`` members."""
    if not 0 <= m < members:
        raise ValueError(f"member must be in [0, {members}), got {m}")


def module_rows(module: nn.Module, start: int, stop: int) -> dict[str, torch.Tensor]:
    """Rows ``start:stop`` of the member axis of every tensor in a stacked ``module``'s state dict (cloned)."""
    return {name: t[start:stop].clone() for name, t in module.state_dict().items()}


def optimizer_rows(opt: Any, start: int, stop: int) -> dict[str, Any]:
    """Rows ``start:stop`` of a :class:`~unav_core.agents.optim.FlatAdam` over stacked parameters, as the
    state dict of one over theirs alone: its step count and its moments (:func:`member_flat`)."""
    return {"steps": opt.steps, **{k: member_flat(getattr(opt, k), opt.params, start, stop) for k in MOMENTS}}


def stack_optimizer_states(states: Sequence[dict[str, Any]], opt: Any) -> dict[str, Any]:
    """The inverse of :func:`optimizer_rows`: the state dict of ``opt`` (over the stacked parameters) from the
    members' own optimiser states, in member order (they share one step count)."""
    return {"steps": states[0]["steps"], **{k: stack_flats([s[k] for s in states], opt.params) for k in MOMENTS}}
