"""Networks shared by the learners: encoder φ, goal embedding ψ, memory core, actor/critic heads.

The networks are built from the environment's observation space only (``roads (K, F_road)``,
``ego (F_ego,)``, ``goal (F_goal,)``, ``action_mask (K+1,)``), so one policy fits every city.

* φ(s_t) — :class:`StateEncoder`: a road MLP shared by the K outgoing-road slots (a graph
  encoder over the node's out-edges), the per-slot embeddings kept in slot order (the actor
  must tell the roads apart) together with their mean, plus the ego features, through one
  more layer. Empty slots are whatever the env puts there (its features say a slot is empty).
  With the env's local map (``EnvConfig.local_map = "ego_graph"``, Algorithm 1 step 5's graph
  encoder) each slot's row also carries the roads beyond that road (its ahead tree,
  :mod:`unav_core.env.local_map`); :class:`LocalMapEncoder` embeds every road of the tree with a
  shared MLP and pools them per slot (mean and max over the valid roads), and the pooled vector
  joins the slot's one-hop features at the road MLP's input: a two-level graph encoder whose
  messages flow from the roads ahead into the slot they lie beyond.
* ψ(g) — :class:`GoalEncoder`: one layer over the goal features.
* Core — LSTM (Eq. 12–17, :class:`~unav_core.agents.lstm.MemberLSTM`) over
  x_t = [φ(s_t), ψ(g), onehot(a_{t-1}), r_{t-1}] (Eq. 11), or for the memoryless ablation a tanh
  layer over [φ(s_t), ψ(g)].
* Heads — actor logits W_π h_t + b_π, softmax over the *valid* actions only (Eq. 18);
  critic W_v h_t + b_v (Eq. 19).

Members: every layer of :class:`ActorCritic` and :class:`GoalConditionedMLP` can hold several
independent networks of one shape (:class:`EnsembleLinear` layers, one batched matrix product per
layer for all of them): SAC's twin critics, and a population's members
(:mod:`unav_core.agents.population`). :class:`ActorCritic` always has a member axis (a PPO learner
alone is a population of one), so a learner and a population member run the same code.

Optimisation: :class:`~unav_core.agents.optim.MemberAdam` keeps a learner's parameters and gradients
in one flat buffer each, so Adam and the gradient-norm clip are a handful of vector operations per step.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from ..env.config import LOCAL_MAP_FEATURES, ROAD_FEATURES
from .lstm import MemberLSTM

OBS_KEYS = ("roads", "ego", "goal", "action_mask")
"""Observation fields every learner reads (the env's ``Dict`` space, see CONTRACTS)."""


@dataclass(frozen=True)
class ObsShapes:
    """Sizes read from the env's observation space."""

    n_slots: int
    """K: outgoing-road slots (``EnvConfig.max_actions_roads``)."""
    road_features: int
    """Columns of a slot's row: the one-hop features, then its local map (``local_map_roads`` roads)."""
    ego_features: int
    goal_features: int
    local_map_roads: int = 0
    """S: roads of each slot's local map (0 without a local map)."""

    @property
    def one_hop_features(self) -> int:
        """Columns of a slot's row before its local map."""
        return self.road_features - self.local_map_roads * len(LOCAL_MAP_FEATURES)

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
        extra = int(f_road) - len(ROAD_FEATURES)  # optional one-hop columns (< 10: ``visited``), then the local map
        if extra < 0:
            raise ValueError(f"roads has {f_road} columns per slot: expected at least the {len(ROAD_FEATURES)} "
                             f"one-hop features (then optional ones and {len(LOCAL_MAP_FEATURES)} per local-map road)")
        return cls(int(k), int(f_road), int(space["ego"].shape[0]), int(space["goal"].shape[0]),
                   extra // len(LOCAL_MAP_FEATURES))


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
    local_map_hidden: int = 16
    """Width of the local-map road MLP (10 features per road ahead); its mean and max pools, 2 × this,
    join each slot's one-hop features."""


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


class EnsembleLinear(nn.Module):
    """``members`` independent linear layers applied at once: input ``(E, ..., n_in)``, one batched matmul.

    Each member is initialised as :func:`_layer` initialises an ``nn.Linear`` (orthogonal
    weights, zero bias); its weight is stored transposed, ``(n_in, n_out)``.
    """

    def __init__(self, members: int, n_in: int, n_out: int, *, std: float):
        super().__init__()
        weights = [nn.init.orthogonal_(torch.empty(n_out, n_in), std).T for _ in range(members)]
        self.weight = nn.Parameter(torch.stack(weights))
        self.bias = nn.Parameter(torch.zeros(members, 1, n_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        e, n_out = self.weight.shape[0], self.weight.shape[-1]
        y = torch.baddbmm(self.bias, x.reshape(e, -1, x.shape[-1]), self.weight)
        return y.view(*x.shape[:-1], n_out)


def _layer(n_in: int, n_out: int, *, std: float = float(np.sqrt(2)), members: int = 0) -> nn.Module:
    """Linear layer with orthogonal weights and zero bias (CleanRL's ``layer_init``); with
    ``members`` > 0 that many independent ones as one :class:`EnsembleLinear`."""
    if members:
        return EnsembleLinear(members, n_in, n_out, std=std)
    layer = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(layer.weight, std)
    nn.init.zeros_(layer.bias)
    return layer


class LocalMapEncoder(nn.Module):
    """The ego graph's roads beyond each slot: a shared MLP per road, mean- and max-pooled over the
    slot's valid roads (``(..., K, S, F)`` → ``(..., K, 2 · local_map_hidden)``; zeros for a slot
    with no road beyond it)."""

    _VALID = LOCAL_MAP_FEATURES.index("valid")

    def __init__(self, cfg: NetConfig, *, members: int = 0):
        super().__init__()
        h = cfg.local_map_hidden
        self.road = nn.Sequential(_layer(len(LOCAL_MAP_FEATURES), h, members=members), nn.Tanh(),
                                  _layer(h, h, members=members), nn.Tanh())

    def forward(self, local_map: torch.Tensor) -> torch.Tensor:
        valid = local_map[..., self._VALID:self._VALID + 1]  # (..., K, S, 1)
        e = self.road(local_map) * valid
        count = valid.sum(-2)
        mean = e.sum(-2) / count.clamp(min=1.0)
        top = (e - 2.0 * (1.0 - valid)).amax(-2) * (count > 0)  # tanh outputs lie in [-1, 1]: padding never wins
        return torch.cat([mean, top], dim=-1)


class StateEncoder(nn.Module):
    """φ(s_t): shared road MLP over the K slots (each slot's local map pooled into its input when the
    env has one), slot-ordered and mean-pooled, plus ego features."""

    def __init__(self, shapes: ObsShapes, cfg: NetConfig, *, members: int = 0):
        super().__init__()
        h, m = cfg.road_hidden, members
        self.shapes = shapes
        self.local_map = LocalMapEncoder(cfg, members=m) if shapes.local_map_roads else None
        n_in = shapes.one_hop_features + (2 * cfg.local_map_hidden if self.local_map is not None else 0)
        self.road = nn.Sequential(_layer(n_in, h, members=m), nn.Tanh(), _layer(h, h, members=m), nn.Tanh())
        self.out = nn.Sequential(_layer(shapes.n_slots * h + h + shapes.ego_features, cfg.state_dim, members=m),
                                 nn.Tanh())

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        roads = obs["roads"]
        if self.local_map is not None:  # [one-hop features, pooled local map] per slot
            f1 = self.shapes.one_hop_features
            ahead = roads[..., f1:].unflatten(-1, (self.shapes.local_map_roads, len(LOCAL_MAP_FEATURES)))
            roads = torch.cat([roads[..., :f1], self.local_map(ahead)], dim=-1)
        e = self.road(roads)  # (B, K, H): the same MLP on every slot
        return self.out(torch.cat([e.flatten(-2), e.mean(-2), obs["ego"]], dim=-1))


class GoalEncoder(nn.Module):
    """ψ(g): goal embedding."""

    def __init__(self, shapes: ObsShapes, cfg: NetConfig, *, members: int = 0):
        super().__init__()
        self.net = nn.Sequential(_layer(shapes.goal_features, cfg.goal_dim, members=members), nn.Tanh())

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.net(obs["goal"])


def masked_logits(logits: torch.Tensor, mask: torch.Tensor, *, check: bool = True) -> torch.Tensor:
    """Set the logits of invalid actions to the lowest float so softmax gives them 0 (Eq. 18).

    ``check=False`` skips the check below (a host read): for masks checked when they were acted on
    (an update's replay).

    Raises
    ------
    ValueError
        If some row has no valid action.
    """
    valid = mask > 0.5
    if check and not bool(valid.any(-1).all()):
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


class GoalConditionedMLP(nn.Module):
    """[φ(s), ψ(g)] → tanh layer → ``n_out`` outputs (SAC's actor logits or Q-value per action).

    With ``members`` > 0 it holds that many independent networks of this shape (SAC's twin
    critics, a population's members) evaluated together, one batched matmul per layer; the
    output is then ``(members, B, n_out)``.
    """

    def __init__(self, shapes: ObsShapes, cfg: NetConfig, n_out: int, *, out_std: float, members: int = 0):
        super().__init__()
        self.members = members
        self.phi = StateEncoder(shapes, cfg, members=members)
        self.psi = GoalEncoder(shapes, cfg, members=members)
        self.core = nn.Sequential(_layer(cfg.state_dim + cfg.goal_dim, cfg.core_dim, members=members), nn.Tanh())
        self.out = _layer(cfg.core_dim, n_out, std=out_std, members=members)

    def forward(self, obs: dict[str, torch.Tensor], *, per_member: bool = False) -> torch.Tensor:
        """Outputs ``(B, n_out)``, or ``(members, B, n_out)`` with members; ``per_member``: the
        observation fields already carry a leading member axis (each member its own states)."""
        if self.members and not per_member:  # every member sees the same observation
            obs = {k: v.expand(self.members, *v.shape) for k, v in obs.items()}
        return self.out(self.core(torch.cat([self.phi(obs), self.psi(obs)], dim=-1)))


class ActorCritic(nn.Module):
    """φ, ψ, a memory core (LSTM or MLP) and the actor/critic heads, for ``members`` independent networks.

    Every input carries a leading member axis: observation fields ``(S, R, ...)`` (member ``s``'s
    R rows), previous actions and rewards ``(S, R)``, LSTM states ``(S, R, H)``; member ``s``'s
    outputs depend on its own parameters and rows only.
    """

    def __init__(self, shapes: ObsShapes, cfg: NetConfig, *, use_lstm: bool, members: int = 1):
        super().__init__()
        self.shapes, self.cfg, self.use_lstm, self.members = shapes, cfg, use_lstm, members
        self.phi = StateEncoder(shapes, cfg, members=members)
        self.psi = GoalEncoder(shapes, cfg, members=members)
        n_in = cfg.state_dim + cfg.goal_dim
        if use_lstm:
            self.lstm = MemberLSTM(members, n_in + shapes.n_actions + 1, cfg.core_dim)  # Eq. 12–17
        else:
            self.mlp = nn.Sequential(_layer(n_in, cfg.core_dim, members=members), nn.Tanh())
        self.actor = _layer(cfg.core_dim, shapes.n_actions, std=0.01, members=members)  # W_π, b_π (Eq. 18)
        self.critic = _layer(cfg.core_dim, 1, std=1.0, members=members)  # W_v, b_v (Eq. 19)

    def initial_state(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Zero (h_0, c_0), ``(S, n, H)`` each, for ``n`` envs per member (Algorithm 1, line 9); ``H = 0``
        without LSTM."""
        size = self.cfg.core_dim if self.use_lstm else 0
        return torch.zeros(self.members, n, size), torch.zeros(self.members, n, size)

    def lstm_input(self, obs: dict[str, torch.Tensor], prev_action: torch.Tensor,
                   prev_reward: torch.Tensor) -> torch.Tensor:
        """x_t = [φ(s_t), ψ(g), onehot(a_{t-1}), r_{t-1}] (Eq. 11); a_{-1} = none (zeros), r_{-1} = 0.

        ``prev_action`` is ``-1`` where there is no previous action in the episode.
        """
        onehot = nn.functional.one_hot(prev_action.clamp(min=0), self.shapes.n_actions).to(torch.float32)
        onehot = onehot * (prev_action >= 0).unsqueeze(-1)
        return torch.cat([self.phi(obs), self.psi(obs), onehot, prev_reward.unsqueeze(-1)], dim=-1)

    def heads(self, h: torch.Tensor, mask: torch.Tensor, *, check: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        """Masked actor logits (Eq. 18; ``check`` as in :func:`masked_logits`) and critic value (Eq. 19)
        from the core output h_t."""
        return masked_logits(self.actor(h), mask, check=check), self.critic(h).squeeze(-1)

    def step(self, obs: dict[str, torch.Tensor], prev_action: torch.Tensor, prev_reward: torch.Tensor,
             state: tuple[torch.Tensor, torch.Tensor], *, check: bool = True):
        """One time step for every member's envs: ``(logits (S, n, |A|), value (S, n), new_state)``."""
        if self.use_lstm:
            h, c = self.lstm.step(self.lstm_input(obs, prev_action, prev_reward), *state)
            state = (h, c)
        else:
            h = self.mlp(torch.cat([self.phi(obs), self.psi(obs)], dim=-1))
        logits, value = self.heads(h, obs["action_mask"], check=check)
        return logits, value, state

    def replay(self, obs: dict[str, torch.Tensor], prev_action: torch.Tensor, prev_reward: torch.Tensor,
               keep: torch.Tensor | None, h0: tuple[torch.Tensor, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Logits ``(S, L·B, |A|)`` and values ``(S, L·B)`` of B sequences of L steps per member, the
        LSTM in one call.

        Parameters
        ----------
        obs, prev_action, prev_reward
            Inputs of each member's ``L·B`` minibatch steps, time-major: row ``l·B + b`` is step ``l``
            of sequence ``b``.
        keep
            ``(S, L, B)`` float: 0 where an episode starts inside a sequence (the state is reset
            there, as in the rollout), else 1; row 0 is 1 (each sequence continues its stored
            state). ``None``: no episode starts inside any sequence (whole episodes, or pieces of
            one), replayed by ``nn.LSTM``'s kernel (:meth:`~unav_core.agents.lstm.MemberLSTM.replay`).
        h0
            ``(S, B, H)`` hidden and cell states stored at each sequence's first step (truncated BPTT).
        """
        if not self.use_lstm:
            return self.step(obs, prev_action, prev_reward, h0, check=False)[:2]
        S, B = h0[0].shape[:2]
        x = self.lstm_input(obs, prev_action, prev_reward).view(S, -1, B, self.lstm.input_size).transpose(0, 1)
        core = self.lstm.replay(x, h0[0], h0[1], None if keep is None else keep.transpose(0, 1))
        return self.heads(core.transpose(0, 1).reshape(S, x.shape[0] * B, -1), obs["action_mask"], check=False)
