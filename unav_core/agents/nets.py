"""Networks shared by the learners: encoder φ, goal embedding ψ, memory core, actor/critic heads.

The networks are built from the environment's observation space only (``roads (K, F_road)``,
``ego (F_ego,)``, ``goal (F_goal,)``, ``action_mask (K+1,)``), so one policy fits every city.

* φ(s_t) — :class:`StateEncoder`: a road MLP shared by the K outgoing-road slots (a graph
  encoder over the node's out-edges), the per-slot embeddings kept in slot order (the actor
  must tell the roads apart) together with their mean, plus the ego features, through one
  more layer. Empty slots are whatever the env puts there (its features say a slot is empty).
* ψ(g) — :class:`GoalEncoder`: one layer over the goal features.
* Core — LSTM (Eq. 12–17, ``torch.nn.LSTM``) over x_t = [φ(s_t), ψ(g), onehot(a_{t-1}), r_{t-1}]
  (Eq. 11), or for the memoryless ablation a tanh layer over [φ(s_t), ψ(g)].
* Heads — actor logits W_π h_t + b_π, softmax over the *valid* actions only (Eq. 18);
  critic W_v h_t + b_v (Eq. 19).

Recurrent training replays whole rollout sequences with a few ``nn.LSTM`` calls per
minibatch, not a loop over time steps: each env's sequence is cut at episode starts into
segments (:func:`episode_segments`); the first segment of each env starts from the hidden
state stored at the rollout start and every later one from zeros — the same resets the
rollout made (:meth:`ActorCritic.replay`).
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from torch import nn

OBS_KEYS = ("roads", "ego", "goal", "action_mask")
"""Observation fields every learner reads (the env's ``Dict`` space, see CONTRACTS)."""


@dataclass(frozen=True)
class ObsShapes:
    """Sizes read from the env's observation space."""

    n_slots: int
    """K: outgoing-road slots (``EnvConfig.max_actions_roads``)."""
    road_features: int
    ego_features: int
    goal_features: int

    @property
    def n_actions(self) -> int:
        """K roads plus the wait action."""
        return self.n_slots + 1

    @classmethod
    def from_space(cls, space: gym.spaces.Dict) -> ObsShapes:
        """Read the shapes from a (single-env) observation space.

        Raises
        ------
        ValueError
            If a field is missing or the mask does not have K + 1 entries.
        """
        missing = [k for k in OBS_KEYS if k not in space.spaces]
        if missing:
            raise ValueError(f"observation space lacks {missing}: learners need the fields {OBS_KEYS}")
        k, f_road = space["roads"].shape
        if space["action_mask"].shape != (k + 1,):
            raise ValueError(f"action_mask has shape {space['action_mask'].shape}, expected ({k + 1},) "
                             f"for {k} road slots plus wait")
        return cls(int(k), int(f_road), int(space["ego"].shape[0]), int(space["goal"].shape[0]))


@dataclass(frozen=True)
class NetConfig:
    """Network sizes (the paper gives none; sources per field)."""

    road_hidden: int = 32
    """Width of the per-road MLP (13 features per road)."""
    state_dim: int = 64
    """Size of φ(s_t) (a node has at most 8 roads; compute per env step is the budget)."""
    goal_dim: int = 16
    """Size of ψ(g) (3 goal features)."""
    core_dim: int = 128
    """LSTM hidden size (CleanRL ``ppo_atari_lstm``: 128); also the MLP core width."""


def to_tensors(obs: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    """Wrap the env's numpy observation fields as float32 tensors (no copy when already float32)."""
    return {k: torch.as_tensor(obs[k], dtype=torch.float32) for k in OBS_KEYS}


class NonFiniteError(FloatingPointError):
    """A loss or gradient became NaN or infinite during an update."""


def check_finite_reward(reward: np.ndarray) -> None:
    """Refuse a NaN/inf reward from the env before it reaches a network input or a target.

    Raises
    ------
    NonFiniteError
        Naming the first env with a bad reward.
    """
    bad = ~np.isfinite(reward)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise NonFiniteError(f"env {i} returned reward {float(reward[i])}; check the env's reward terms and data")


def optimizer_step(loss: torch.Tensor, optimizer: torch.optim.Optimizer, *, max_grad_norm: float | None,
                   what: str) -> None:
    """Backpropagate ``loss`` and step, refusing NaN/inf in the loss or the gradient.

    Raises
    ------
    NonFiniteError
        Before any parameter changes, naming ``what`` and the offending value.
    """
    if not torch.isfinite(loss):
        raise NonFiniteError(f"{what} is {loss.detach().item()}; the update was not applied")
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    params = [p for group in optimizer.param_groups for p in group["params"] if p.grad is not None]
    if max_grad_norm is None:
        norm = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(p.grad) for p in params]))
    else:
        norm = nn.utils.clip_grad_norm_(params, max_grad_norm)
    if not torch.isfinite(norm):
        raise NonFiniteError(f"gradient norm of {what} is {float(norm)}; the update was not applied")
    optimizer.step()


def _layer(n_in: int, n_out: int, *, std: float = float(np.sqrt(2))) -> nn.Linear:
    """Linear layer with orthogonal weights and zero bias (CleanRL's ``layer_init``)."""
    layer = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(layer.weight, std)
    nn.init.zeros_(layer.bias)
    return layer


class StateEncoder(nn.Module):
    """φ(s_t): shared road MLP over the K slots, slot-ordered and mean-pooled, plus ego features."""

    def __init__(self, shapes: ObsShapes, cfg: NetConfig):
        super().__init__()
        h = cfg.road_hidden
        self.road = nn.Sequential(_layer(shapes.road_features, h), nn.Tanh(), _layer(h, h), nn.Tanh())
        self.out = nn.Sequential(_layer(shapes.n_slots * h + h + shapes.ego_features, cfg.state_dim), nn.Tanh())

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        e = self.road(obs["roads"])  # (B, K, H): the same MLP on every slot
        return self.out(torch.cat([e.flatten(-2), e.mean(-2), obs["ego"]], dim=-1))


class GoalEncoder(nn.Module):
    """ψ(g): goal embedding."""

    def __init__(self, shapes: ObsShapes, cfg: NetConfig):
        super().__init__()
        self.net = nn.Sequential(_layer(shapes.goal_features, cfg.goal_dim), nn.Tanh())

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.net(obs["goal"])


def masked_logits(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Set the logits of invalid actions to the lowest float so softmax gives them 0 (Eq. 18).

    Raises
    ------
    ValueError
        If some row has no valid action.
    """
    valid = mask > 0.5
    if not bool(valid.any(-1).all()):
        raise ValueError("an action mask row has no valid action; the env must always allow one (wait)")
    return logits.masked_fill(~valid, torch.finfo(logits.dtype).min)


def sample_actions(logits: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Sample one action per row from softmax(masked logits); zero-probability actions are never drawn."""
    return torch.multinomial(torch.softmax(logits, -1), 1, generator=generator).squeeze(-1)


def masked_entropy(logits: torch.Tensor) -> torch.Tensor:
    """H(π(·|s)) of softmax(masked logits), with 0·log 0 = 0 for the masked actions."""
    logp = torch.log_softmax(logits, -1)
    p = logp.exp()
    return -(p * logp.masked_fill(p == 0, 0.0)).sum(-1)


@dataclass(frozen=True)
class Segments:
    """Rollout sequences cut at episode starts, as index arrays into the env-major flat rollout.

    The flat index of step ``t`` of env ``n`` is ``n * T + t``.
    """

    index: np.ndarray
    """``(L, S)`` flat step index per position of each segment, ``-1`` past its end."""
    lengths: np.ndarray
    """``(S,)`` steps per segment."""
    env: np.ndarray
    """``(S,)`` env of each segment."""
    carries_state: np.ndarray
    """``(S,)`` True for a segment that begins at the rollout start (it continues the stored hidden state)."""


def episode_segments(starts: np.ndarray, envs: np.ndarray) -> Segments:
    """Cut the T-step sequences of ``envs`` at episode starts.

    Parameters
    ----------
    starts
        ``(T, N)`` bool, True where a new episode begins at that step (the hidden state is reset).
    envs
        Envs to include (a minibatch of whole env sequences), in order.
    """
    T = starts.shape[0]
    s = starts[:, envs].T.copy()  # (B, T) env-major
    s[:, 0] = True  # every env sequence opens a segment
    flat_start = s.ravel()
    seg_id = np.cumsum(flat_start) - 1
    first = np.flatnonzero(flat_start)
    lengths = np.diff(np.append(first, flat_start.size))
    pos = np.arange(flat_start.size) - first[seg_id]
    b = np.repeat(np.arange(len(envs)), T)
    flat = envs[b] * T + np.tile(np.arange(T), len(envs))
    index = np.full((int(lengths.max()), first.size), -1, dtype=np.int64)
    index[pos, seg_id] = flat
    return Segments(index=index, lengths=lengths, env=envs[b[first]], carries_state=(first % T) == 0)


class GoalConditionedMLP(nn.Module):
    """[φ(s), ψ(g)] → tanh layer → ``n_out`` outputs (SAC's actor logits or Q-value per action)."""

    def __init__(self, shapes: ObsShapes, cfg: NetConfig, n_out: int, *, out_std: float):
        super().__init__()
        self.phi = StateEncoder(shapes, cfg)
        self.psi = GoalEncoder(shapes, cfg)
        self.core = nn.Sequential(_layer(cfg.state_dim + cfg.goal_dim, cfg.core_dim), nn.Tanh())
        self.out = _layer(cfg.core_dim, n_out, std=out_std)

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.out(self.core(torch.cat([self.phi(obs), self.psi(obs)], dim=-1)))


class ActorCritic(nn.Module):
    """φ, ψ, a memory core (LSTM or MLP) and the actor/critic heads."""

    def __init__(self, shapes: ObsShapes, cfg: NetConfig, *, use_lstm: bool):
        super().__init__()
        self.shapes, self.cfg, self.use_lstm = shapes, cfg, use_lstm
        self.phi = StateEncoder(shapes, cfg)
        self.psi = GoalEncoder(shapes, cfg)
        n_in = cfg.state_dim + cfg.goal_dim
        if use_lstm:
            self.lstm = nn.LSTM(n_in + shapes.n_actions + 1, cfg.core_dim)  # Eq. 12–17
            for name, p in self.lstm.named_parameters():
                if "bias" in name:
                    nn.init.zeros_(p)
                else:
                    nn.init.orthogonal_(p, 1.0)
        else:
            self.mlp = nn.Sequential(_layer(n_in, cfg.core_dim), nn.Tanh())
        self.actor = _layer(cfg.core_dim, shapes.n_actions, std=0.01)  # W_π, b_π (Eq. 18)
        self.critic = _layer(cfg.core_dim, 1, std=1.0)  # W_v, b_v (Eq. 19)

    def initial_state(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Zero (h_0, c_0) for ``n`` envs (Algorithm 1, line 9); empty tensors without LSTM."""
        size = self.cfg.core_dim if self.use_lstm else 0
        return torch.zeros(1, n, size), torch.zeros(1, n, size)

    def lstm_input(self, obs: dict[str, torch.Tensor], prev_action: torch.Tensor,
                   prev_reward: torch.Tensor) -> torch.Tensor:
        """x_t = [φ(s_t), ψ(g), onehot(a_{t-1}), r_{t-1}] (Eq. 11); a_{-1} = none (zeros), r_{-1} = 0.

        ``prev_action`` is ``-1`` where there is no previous action in the episode.
        """
        onehot = nn.functional.one_hot(prev_action.clamp(min=0), self.shapes.n_actions).to(torch.float32)
        onehot = onehot * (prev_action >= 0).unsqueeze(-1)
        return torch.cat([self.phi(obs), self.psi(obs), onehot, prev_reward.unsqueeze(-1)], dim=-1)

    def heads(self, h: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Masked actor logits (Eq. 18) and critic value (Eq. 19) from the core output h_t."""
        return masked_logits(self.actor(h), mask), self.critic(h).squeeze(-1)

    def lstm_step(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]
                  ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """One LSTM step written out (Eq. 12–17) with the weights of ``self.lstm``.

        Numerically the cell ``nn.LSTM`` runs (gate order i, f, g, o), at a third of its
        per-call cost for one step of a small batch; training replays use ``nn.LSTM`` itself.
        """
        h, c = state[0][0], state[1][0]
        lstm = self.lstm
        gates = x @ lstm.weight_ih_l0.T + lstm.bias_ih_l0 + h @ lstm.weight_hh_l0.T + lstm.bias_hh_l0
        gi, gf, gc, go = gates.chunk(4, dim=-1)
        i = torch.sigmoid(gi)  # Eq. 12: input gate
        f = torch.sigmoid(gf)  # Eq. 13: forget gate
        o = torch.sigmoid(go)  # Eq. 14: output gate
        c_tilde = torch.tanh(gc)  # Eq. 15: candidate memory
        c = f * c + i * c_tilde  # Eq. 16: C_t = f_t ⊙ C_{t-1} + i_t ⊙ C̃_t (the paper's "C_t ⊙ C_{t-1}" means f_t)
        h = o * torch.tanh(c)  # Eq. 17
        return h, (h.unsqueeze(0), c.unsqueeze(0))

    def step(self, obs: dict[str, torch.Tensor], prev_action: torch.Tensor, prev_reward: torch.Tensor,
             state: tuple[torch.Tensor, torch.Tensor]):
        """One time step for a batch of envs: ``(logits, value, new_state)``."""
        if self.use_lstm:
            h, state = self.lstm_step(self.lstm_input(obs, prev_action, prev_reward), state)
        else:
            h = self.mlp(torch.cat([self.phi(obs), self.psi(obs)], dim=-1))
        logits, value = self.heads(h, obs["action_mask"])
        return logits, value, state

    def replay(self, obs: dict[str, torch.Tensor], prev_action: torch.Tensor, prev_reward: torch.Tensor,
               segments: Segments, flat_index: np.ndarray, h0: tuple[torch.Tensor, torch.Tensor]):
        """Logits and values for minibatch steps, the LSTM run over whole episode segments.

        The segments are sorted by length and split into ``max(1, longest // 8)`` groups; each
        group is padded to its longest segment and goes through one ``nn.LSTM`` call (padding
        sits after a segment's end, so it never changes a valid output). Measured on this CPU
        for 64 sequences of 32 steps: about 1.5× one call over the unsplit sequences, less than
        packed sequences (2–3×) or a Python loop over time steps with per-step resets (2.5×);
        for 8-step sequences a single padded call is fastest.

        Parameters
        ----------
        obs, prev_action, prev_reward
            Inputs of the minibatch steps, in the order of ``flat_index``.
        segments
            The minibatch's episode segments (:func:`episode_segments`).
        flat_index
            Env-major flat rollout index of each minibatch step (row order of ``obs``).
        h0
            ``(1, N, H)`` hidden and cell states stored at the rollout start (truncated BPTT).
        """
        if not self.use_lstm:
            return self.step(obs, prev_action, prev_reward, h0)[:2]
        x = self.lstm_input(obs, prev_action, prev_reward)
        row = np.zeros(int(flat_index.max()) + 1, dtype=np.int64)
        row[flat_index] = np.arange(flat_index.size)
        carry = torch.from_numpy(segments.carries_state).to(torch.float32).view(1, -1, 1)
        env = torch.from_numpy(segments.env)
        h, c = (s[:, env] * carry for s in h0)  # stored state for a first segment, zeros after a reset
        outs, rows = [], []
        order = np.argsort(-segments.lengths, kind="stable")
        n_groups = min(max(1, int(segments.lengths.max()) // 8), order.size)
        for group in np.array_split(order, n_groups):
            length = int(segments.lengths[group[0]])
            index = segments.index[:length, group]
            valid = index >= 0
            seq_rows = row[index.clip(0)]
            g = torch.from_numpy(group)
            out, _ = self.lstm(x[torch.from_numpy(seq_rows)], (h[:, g], c[:, g]))
            outs.append(out[torch.from_numpy(valid)])
            rows.append(seq_rows[valid])
        core = torch.cat(outs)[torch.from_numpy(np.argsort(np.concatenate(rows)))]
        return self.heads(core, obs["action_mask"])


def check_config_ranges(config, *, positive: tuple[str, ...], unit: tuple[str, ...]) -> None:
    """Raise ``ValueError`` naming the field if one of ``positive`` is not > 0 or one of ``unit``
    lies outside [0, 1] (shared validation of the learner configs)."""
    name = type(config).__name__
    for field_name in positive:
        if not getattr(config, field_name) > 0:
            raise ValueError(f"{name}.{field_name} must be positive, got {getattr(config, field_name)!r}")
    for field_name in unit:
        if not 0 <= getattr(config, field_name) <= 1:
            raise ValueError(f"{name}.{field_name} must lie in [0, 1], got {getattr(config, field_name)!r}")
