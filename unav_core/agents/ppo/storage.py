"""What PPO keeps between collecting and learning: the rollout schedule's T × N transitions
(:class:`RolloutStorage`, cut into replayed sequences by :meth:`RolloutStorage.sequences`) and Algorithm 1's
episodes in flight and each finished one's replay (:class:`EpisodeStore`, :func:`member_replay`).

With ``PPOConfig.schedule = "episode"`` the learner keeps, per env, the transitions of the episode
that env is driving (:class:`EpisodeStore`); when an episode ends, its transitions become one
:class:`Episode`, and the learner runs one PPO update on it alone (:mod:`unav_core.agents.ppo`;
a population's members' episodes in one batched update).

With ``"rollout"`` it keeps every step of the N envs for T steps (CleanRL's buffers, in one
:class:`RolloutStorage`) and the LSTM state each replayed sequence of ``L = sequence_steps`` steps starts from.

An episode is replayed as the rollout drove it (:func:`member_replay`, one episode per member of a
population at once): with truncated BPTT
(``bptt_steps = L > 0``) its T steps are cut into ``C = ceil(T / L)`` sequences of L steps, each
starting from the LSTM state stored at its first step (zeros for the first: Algorithm 1, line 9),
the last one padded (padded outputs never enter a loss, and a step's
output depends only on earlier steps); with whole-episode memory (``bptt_steps = 0``) the episode
is one sequence of T steps from the zero state, so the gradient of any step's loss reaches every
earlier step of the episode. No episode starts inside these sequences, so they are replayed by
``nn.LSTM``'s own loop (``ActorCritic.replay`` with ``keep=None``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..nets import OBS_KEYS, ObsShapes


def observation_fields(shapes: ObsShapes) -> dict[str, tuple[int, ...]]:
    """Shape of one env's value of each observation field the learner stores (:data:`OBS_KEYS`)."""
    return {"roads": (shapes.n_slots, shapes.road_features), "ego": (shapes.ego_features,),
            "goal": (shapes.goal_features,), "action_mask": (shapes.n_actions,)}


def pack(columns: dict[str, torch.Tensor], lead: int) -> tuple[torch.Tensor, dict[str, tuple[int, int]]]:
    """Concatenate float columns ``(*lead dims, width)`` along the last axis: ``(data, name → (start, stop))``.

    ``lead`` is the number of leading (batch) dimensions the columns share; a column without a
    width axis counts as width 1.
    """
    blocks = [v.reshape(*v.shape[:lead], -1).float() for v in columns.values()]
    bounds = np.cumsum([0] + [b.shape[-1] for b in blocks])
    return torch.cat(blocks, -1), dict(zip(columns, zip(bounds[:-1].tolist(), bounds[1:].tolist())))


def unpack(rows: torch.Tensor, layout: dict[str, tuple[int, int]], shapes: ObsShapes) -> dict[str, torch.Tensor]:
    """Columns of ``rows (..., F)``: width-1 columns as ``(...)``, the observation fields in their shapes
    (``(..., K, F_road)`` for the roads)."""
    col = {name: rows[..., a] if b == a + 1 else rows[..., a:b] for name, (a, b) in layout.items()}
    for name, shape in observation_fields(shapes).items():
        if len(shape) > 1:
            col[name] = col[name].reshape(*rows.shape[:-1], *shape)
    return col


def observation(col: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The observation fields of unpacked columns."""
    return {k: col[k] for k in OBS_KEYS}


def transition_columns(step: dict[str, Any]) -> dict[str, torch.Tensor]:
    """The stored fields of one vector step's transitions (the layout of an :class:`EpisodeStore` row)."""
    return {**step["obs"], "prev_action": step["prev_action"], "prev_reward": step["prev_reward"],
            "action": step["action"], "logp": step["logp"], "value": step["value"], "reward": step["reward"]}


def row_layout(shapes: ObsShapes) -> dict[str, tuple[int, int]]:
    """Column name → (start, stop) of a transition row (:func:`transition_columns` packed)."""
    obs = {k: torch.zeros(1, *shape) for k, shape in observation_fields(shapes).items()}
    scalars = ("prev_action", "prev_reward", "action", "logp", "value", "reward")
    return pack(transition_columns({"obs": obs, **{k: torch.zeros(1) for k in scalars}}), 1)[1]


@dataclass
class Episode:
    """One finished episode: its transitions (rows of the store's layout) and the LSTM state entering each step."""

    rows: torch.Tensor
    """``(T, F)``: step t's observation, previous action and reward, action, log-prob, value, reward."""
    states: torch.Tensor
    """``(T, 2, H)``: (h, c) entering step t (zeros at t = 0; ``H = 0`` where none are kept)."""
    acted_at: float = 0.0
    """Mean, over its steps, of its member's gradient steps when each step was acted (the policy lag's input)."""
    row: int = 0
    """The env row that drove it."""

    def __len__(self) -> int:
        return int(self.rows.shape[0])


class EpisodeStore:
    """Per-env transitions of the episodes in flight.

    Parameters
    ----------
    num_envs
        N.
    width
        F, floats per transition row.
    state_size
        H, the LSTM state size (0 keeps no states: no LSTM, or whole-episode memory, which replays from zeros).
    """

    def __init__(self, num_envs: int, width: int, state_size: int, *, capacity: int = 64):
        self.rows = torch.zeros(num_envs, capacity, width)
        self.states = torch.zeros(num_envs, capacity, 2, state_size)
        self.length = np.zeros(num_envs, dtype=np.int64)
        self.acted_at = np.zeros(num_envs)  # per env: sum over its episode's steps of the gradient steps then

    def add(self, rows: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor], gradient_steps: np.ndarray,
            active: np.ndarray) -> None:
        """Append one step of the ``active`` envs (bool ``(N,)``): ``rows (N, F)`` and the ``(N, H)`` states
        (h, c) entering it, acted by policies after ``gradient_steps (N,)`` gradient steps (their members')."""
        if int(self.length.max()) >= self.rows.shape[1]:  # grow by doubling (episodes end at the step limit)
            self.rows = torch.cat([self.rows, torch.zeros_like(self.rows)], 1)
            self.states = torch.cat([self.states, torch.zeros_like(self.states)], 1)
        env = np.flatnonzero(active)
        t = torch.from_numpy(self.length[env])
        env_t = torch.from_numpy(env)
        self.rows[env_t, t] = rows[env_t]
        if self.states.shape[-1]:
            self.states[env_t, t] = torch.stack([state[0][env_t], state[1][env_t]], 1)
        self.length[env] += 1
        self.acted_at[env] += gradient_steps[env]

    def pop(self, done: np.ndarray) -> list[Episode]:
        """The episodes that ended in this step (``done (N,)``), in env order; their envs start afresh."""
        finished = [Episode(self.rows[i, :self.length[i]].clone(), self.states[i, :self.length[i]].clone(),
                            float(self.acted_at[i] / self.length[i]), int(i)) for i in np.flatnonzero(done)]
        self.length[done] = 0
        self.acted_at[done] = 0.0
        return finished


@dataclass
class MemberReplay:
    """One episode per member laid out for one :meth:`~unav_core.agents.nets.ActorCritic.replay` call (no
    episode starts inside its sequences: each episode's sequence 0 starts from the zero state).

    Each member's episode is cut into C sequences of L steps (the shortest episodes padded with zero
    rows, which come after their last step and so change none of its outputs); ``rows`` are time-major,
    row ``l·C + c`` of a member is its step ``c·L + l``, and ``position[t]`` is the row of step t.
    """

    rows: torch.Tensor
    """``(S, L·C, F)``."""
    h0: tuple[torch.Tensor, torch.Tensor]
    """``(S, C, H)`` hidden and cell states entering each sequence's first step."""
    position: torch.Tensor
    """``(T,)``, T the longest episode's length."""


def member_replay(episodes: list[Episode | None], bptt_steps: int, width: int, state_size: int) -> MemberReplay:
    """Cut each member's episode (``None``: that member has none; zero rows) into sequences of ``bptt_steps``
    steps, each from the state stored at its start (0: one sequence, the whole episode, from the zero state
    of size ``state_size``: no states need be stored); ``width`` is F."""
    S = len(episodes)
    T = max(len(e) for e in episodes if e is not None)
    L = T if bptt_steps == 0 else min(bptt_steps, T)
    C = math.ceil(T / L)
    rows = torch.zeros(S, C * L, width)
    states = torch.zeros(S, C * L, 2, state_size)
    for m, e in enumerate(episodes):
        if e is not None:
            rows[m, :len(e)] = e.rows
            if bptt_steps:
                states[m, :len(e)] = e.states
    rows = rows.view(S, C, L, width).transpose(1, 2).reshape(S, L * C, width)  # time-major
    starts = states[:, ::L]  # (S, C, 2, H): the state stored at each sequence's first step; zeros at the start
    t = torch.arange(T)
    return MemberReplay(rows, (starts[:, :, 0], starts[:, :, 1]), (t % L) * C + t // L)


class RolloutStorage:
    """The rollout schedule's T × N transitions and the LSTM state each replayed sequence starts from.

    Parameters
    ----------
    shapes
        The observation's shapes.
    steps, num_envs
        T (``rollout_steps``) and N.
    state_size
        H, the LSTM state size (0 without one).
    sequence_steps
        L: the replayed sequences' length (truncated BPTT; T for one sequence per env); divides T.
    """

    def __init__(self, shapes: ObsShapes, steps: int, num_envs: int, state_size: int, sequence_steps: int):
        T, N, L = steps, num_envs, sequence_steps
        self.steps, self.sequence_steps = T, L
        self.obs = {k: torch.zeros((T, N, *shape)) for k, shape in observation_fields(shapes).items()}
        self.prev_action = torch.zeros((T, N), dtype=torch.int64)
        self.prev_reward = torch.zeros((T, N))
        self.starts = np.zeros((T, N), dtype=bool)
        self.actions = torch.zeros((T, N), dtype=torch.int64)
        self.logp = torch.zeros((T, N))
        self.values = torch.zeros((T, N))
        self.rewards = torch.zeros((T, N))
        self.dones = torch.zeros((T, N))
        self.h = (torch.zeros((T // L, N, state_size)), torch.zeros((T // L, N, state_size)))

    def record(self, t: int, step: dict[str, Any]) -> None:
        """Keep vector step ``t`` (a learner's transition dict) and, at a sequence's first step, the state
        entering it."""
        if t % self.sequence_steps == 0:
            for stored, s in zip(self.h, step["state"]):
                stored[t // self.sequence_steps] = s
        for k in OBS_KEYS:
            self.obs[k][t] = step["obs"][k]
        self.prev_action[t], self.prev_reward[t] = step["prev_action"], step["prev_reward"]
        self.starts[t] = step["starts"]
        self.actions[t], self.logp[t], self.values[t] = step["action"], step["logp"], step["value"]
        self.rewards[t] = step["reward"]
        self.dones[t] = torch.from_numpy(step["done"].astype(np.float32))

    def sequences(self, advantages: torch.Tensor, returns: torch.Tensor, members: int) -> RolloutSequences:
        """Every env's T steps cut into C = T / L sequences of L steps, with the advantages and returns
        ``(T, N)``: member s's sequence q = c·n + j holds steps c·L .. c·L+L−1 of its env j and starts from
        the LSTM state stored there; one float matrix per member, row q·L + l = step l of sequence q, so a
        minibatch is one gather."""
        T, L, S = self.steps, self.sequence_steps, members
        C, n = T // L, self.prev_action.shape[1] // S
        keep = torch.from_numpy(~self.starts).float()
        keep.view(C, L, -1)[:, 0] = 1.0  # a sequence's first step continues its stored state
        columns = {**self.obs, "prev_action": self.prev_action, "prev_reward": self.prev_reward,
                   "action": self.actions, "logp": self.logp, "adv": advantages, "ret": returns, "keep": keep}
        data, layout = pack(columns, 2)
        data = data.view(C, L, S, n, -1).permute(2, 0, 3, 1, 4).reshape(S, C * n * L, -1)
        h0 = tuple(h.view(C, S, n, -1).transpose(0, 1).reshape(S, C * n, -1) for h in self.h)
        return RolloutSequences(data, layout, h0, L, C * n)


@dataclass
class RolloutSequences:
    """A rollout's replayed sequences, per member (:meth:`RolloutStorage.sequences`)."""

    data: torch.Tensor
    """``(S, Q·L, F)``: row q·L + l is step l of sequence q."""
    layout: dict[str, tuple[int, int]]
    """Column name → (start, stop) of a row."""
    h0: tuple[torch.Tensor, torch.Tensor]
    """``(S, Q, H)`` hidden and cell states entering each sequence."""
    length: int
    """L, steps per sequence."""
    count: int
    """Q, sequences per member."""

    def minibatches(self, rngs: Sequence[np.random.Generator], batch_size: int
                    ) -> Iterator[tuple[dict[str, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]]:
        """One pass over the sequences in minibatches of ``batch_size`` sequences, each member in its own
        order (its RNG in ``rngs``): the columns ``(S, L·B)`` (time-major) and the entering states ``(S, B, H)``."""
        S, L, Q = len(rngs), self.length, self.count
        member = torch.arange(S).unsqueeze(1)
        orders = [rng.permutation(Q) for rng in rngs]
        for lo in range(0, Q, batch_size):
            seqs = torch.from_numpy(np.stack([np.sort(order[lo:lo + batch_size]) for order in orders]))
            rows = (seqs.unsqueeze(1) * L + torch.arange(L).view(1, L, 1)).view(S, -1)  # time-major
            yield self.data[member, rows], (self.h0[0][member, seqs], self.h0[1][member, seqs])
