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
* Core — LSTM (Eq. 12–17, the weights of a ``torch.nn.LSTM``) over x_t = [φ(s_t), ψ(g), onehot(a_{t-1}), r_{t-1}]
  (Eq. 11), or for the memoryless ablation a tanh layer over [φ(s_t), ψ(g)].
* Heads — actor logits W_π h_t + b_π, softmax over the *valid* actions only (Eq. 18);
  critic W_v h_t + b_v (Eq. 19).

Recurrent training replays each minibatch of sequences with one call of
:func:`masked_lstm`, a hand-written LSTM over ``(L, B)`` with its own backward pass: the
input projection of all steps is one matrix product, the state is zeroed at episode starts
inside a sequence (a multiply by the ``keep`` mask, the same resets the rollout made), and
the weight gradients are one matrix product each over all steps. Its results equal a
per-step ``nn.LSTMCell`` loop with resets (tested to 1e-5).

Optimisation: :class:`FlatAdam` keeps a learner's parameters and gradients in one flat
buffer each, so Adam and the gradient-norm clip are a handful of vector operations per step.
SAC's twin critics are one :class:`GoalConditionedMLP` with two members (:class:`EnsembleLinear`
layers, one batched matrix product per layer for both).
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from ..env.config import LOCAL_MAP_FEATURES, ROAD_FEATURES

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


class _MaskedLSTM(torch.autograd.Function):
    """Eq. 12–17 over ``(L, B)`` steps with resets, forward and backward written out.

    Inputs: ``x (L, B, I)``, ``h0, c0 (B, H)``, ``keep (L, B, 1)`` (0 zeroes the state before
    that step), ``w_ih (4H, I)``, ``w_hh (4H, H)``, ``bias (4H,)`` (= b_ih + b_hh); gate order
    i, f, g, o as in ``nn.LSTM``. Returns the hidden states ``(L, B, H)``. No gradient flows
    to ``h0``, ``c0`` (truncated BPTT: the stored state is a constant) or ``keep``.

    Both tanh of Eq. 15 and 17 are computed as tanh(z) = 2σ(2z) − 1: on AVX2 CPUs
    ``torch.sigmoid`` runs 2–3× faster than ``torch.tanh`` (``benchmarks/bench_lstm.py``,
    ``benchmarks/README.md``). The candidate's pre-activation is doubled in the weights, so one
    sigmoid covers all four gates, and the cell state is carried doubled (c̃ = 2C, exact in
    floating point), so tanh(C_t) = 2σ(c̃_t) − 1 costs a sigmoid and one fused multiply-add;
    where tanh is as fast as sigmoid (AVX-512) that is one elementwise call more per step.
    The results equal ``nn.LSTM``'s to float32 rounding (tested to 1e-5).
    """

    @staticmethod
    def forward(ctx, x, h0, c0, keep, w_ih, w_hh, bias):
        L, B, _ = x.shape
        H = h0.shape[-1]
        x_proj = torch.addmm(bias, x.reshape(L * B, -1), w_ih.T).view(L, B, 4 * H)  # x_t W_ih + b, all steps
        x_proj[..., 2 * H:3 * H] *= 2  # g's pre-activation doubled: σ(2z) gives tanh(z) below
        w_hh_scaled = w_hh.clone()
        w_hh_scaled[2 * H:3 * H] *= 2
        gates = torch.empty(L, B, 4 * H)  # activated i, f, g, o per step
        state_in = torch.empty(L, B, 2, H)  # (h_{t−1}, 2C_{t−1}) entering step t, after the reset
        state_out = torch.empty(L, B, 2, H)  # (h_t, 2C_t)
        tanh_c = torch.empty(L, B, H)
        pre = torch.empty(B, 4 * H)
        minus_one = torch.tensor(-1.0)
        state = torch.stack([h0, 2 * c0], dim=1)
        steps = zip(keep.unsqueeze(-1).unbind(0), x_proj.unbind(0), state_in.unbind(0), gates.unbind(0),
                    state_out.unbind(0), tanh_c.unbind(0))  # per-step views, made once
        for keep_t, x_t, s_in, act, s_out, tanh_c_t in steps:
            torch.mul(state, keep_t, out=s_in)
            torch.addmm(x_t, s_in[:, 0], w_hh_scaled.T, out=pre)  # pre-activations of i, f, 2·g, o
            torch.sigmoid(pre, out=act)  # Eq. 12–14: i_t, f_t, o_t; σ(2z_g) in g's slot
            i, f, g, o = act.chunk(4, dim=-1)
            torch.add(minus_one, g, alpha=2, out=g)  # Eq. 15: C̃_t = tanh(z_g) = 2σ(2z_g) − 1
            c2 = torch.mul(f, s_in[:, 1], out=s_out[:, 1]).addcmul_(i, g, value=2)  # Eq. 16, doubled: 2C_t
            torch.add(minus_one, torch.sigmoid(c2, out=tanh_c_t), alpha=2, out=tanh_c_t)  # tanh(C_t)
            torch.mul(o, tanh_c_t, out=s_out[:, 0])  # Eq. 17: h_t = o_t ⊙ tanh(C_t)
            state = s_out
        ctx.save_for_backward(x, keep, w_ih, w_hh)
        ctx.intermediates = gates, state_in, tanh_c
        return state_out[:, :, 0].contiguous()

    @staticmethod
    def backward(ctx, grad_hs):
        x, keep, w_ih, w_hh = ctx.saved_tensors
        gates, state_in, tanh_c = ctx.intermediates
        L, B, H = tanh_c.shape
        i, f, g, o = gates.chunk(4, dim=-1)
        # σ' = σ(1 − σ) for i, f, o; tanh' = 1 − tanh² for g; all steps at once, from the forward's values.
        act_grad = gates * (1 - gates)
        act_grad[..., 2 * H:3 * H] = 1 - g * g
        act_grad = act_grad.view(L, B, 4, H)
        # ∂C_t/∂(i, f, g)_t = (C̃_t, C_{t−1}, i_t), times the activation derivative: d pre = dC ⊙ this.
        via_c = torch.stack([g, state_in[:, :, 1], i], dim=2).mul_(act_grad[:, :, :3])
        via_c[:, :, 1] *= 0.5  # the carried cell state is 2C_{t−1}
        via_h = tanh_c * act_grad[:, :, 3]  # ∂h_t/∂o_t ⊙ σ'
        dh_dc = o * (1 - tanh_c * tanh_c)  # ∂h_t/∂C_t
        forget = f * keep  # ∂C_t/∂C_{t−1} through f_t, zero across a reset
        d_pre = torch.empty(L, B, 4, H)
        dh, dc = torch.zeros(B, H), torch.zeros(B, H)
        steps = zip(grad_hs.unbind(0), dh_dc.unbind(0), via_c.unbind(0), via_h.unbind(0), d_pre.unbind(0),
                    keep.unbind(0), forget.unbind(0))  # per-step views, made once
        for grad_h, dh_dc_t, via_c_t, via_h_t, d_pre_t, keep_t, forget_t in reversed(list(steps)):
            dh = dh + grad_h
            dc = dc.addcmul_(dh, dh_dc_t)
            torch.mul(dc.unsqueeze(1), via_c_t, out=d_pre_t[:, :3])
            torch.mul(dh, via_h_t, out=d_pre_t[:, 3])
            dh = (d_pre_t.view(B, 4 * H) @ w_hh).mul_(keep_t)
            dc = dc * forget_t
        d_flat = d_pre.view(L * B, 4 * H)
        grad_x = (d_flat @ w_ih).view_as(x) if ctx.needs_input_grad[0] else None
        h_in = state_in[:, :, 0].reshape(L * B, H)
        return grad_x, None, None, None, d_flat.T @ x.reshape(L * B, -1), d_flat.T @ h_in, d_flat.sum(0)


def masked_lstm(lstm: nn.LSTM, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor], keep: torch.Tensor
                ) -> torch.Tensor:
    """Run the one-layer ``lstm``'s cell over ``x (L, B, I)`` from ``state``, zeroing it where ``keep`` is 0.

    Parameters
    ----------
    lstm
        Holds the weights (``weight_ih_l0``, ``weight_hh_l0``, ``bias_ih_l0``, ``bias_hh_l0``).
    x
        Inputs, time-major.
    state
        ``(h0, c0)``, each ``(B, H)``: the state before step 0.
    keep
        ``(L, B)`` float, 0 where the state is reset to zero before the step (an episode start).

    Returns
    -------
    torch.Tensor
        ``(L, B, H)`` hidden states h_t.
    """
    return _MaskedLSTM.apply(x, state[0].detach(), state[1].detach(), keep.unsqueeze(-1), lstm.weight_ih_l0,
                             lstm.weight_hh_l0, lstm.bias_ih_l0 + lstm.bias_hh_l0)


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
        per-call cost for one step of a small batch; training replays use :func:`masked_lstm`.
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
               keep: torch.Tensor | None, h0: tuple[torch.Tensor, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Logits and values of a minibatch of B sequences of L steps, the LSTM in one call.

        Parameters
        ----------
        obs, prev_action, prev_reward
            Inputs of the ``L·B`` minibatch steps, time-major: row ``l·B + b`` is step ``l`` of
            sequence ``b``.
        keep
            ``(L, B)`` float: 0 where an episode starts inside a sequence (the state is reset
            there, as in the rollout), else 1; row 0 is 1 (each sequence continues its stored
            state); replayed by :func:`masked_lstm`. ``None``: no episode starts inside any
            sequence (whole episodes, or pieces of one), replayed by ``nn.LSTM``'s own loop over
            the same weights (several times faster on long sequences of a small batch).
        h0
            ``(B, H)`` hidden and cell states stored at each sequence's first step (truncated BPTT).
        """
        if not self.use_lstm:
            return self.step(obs, prev_action, prev_reward, h0)[:2]
        B = h0[0].shape[0]
        x = self.lstm_input(obs, prev_action, prev_reward).view(-1, B, self.lstm.input_size)
        if keep is None:
            core = self.lstm(x, (h0[0].detach().unsqueeze(0), h0[1].detach().unsqueeze(0)))[0]
        else:
            core = masked_lstm(self.lstm, x, h0, keep)
        return self.heads(core.reshape(x.shape[0] * B, -1), obs["action_mask"])
