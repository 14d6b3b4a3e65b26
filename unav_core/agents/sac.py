"""Discrete soft actor-critic with action masks (Christodoulou 2019), the SAC baseline of Table 6.

With a categorical policy the expectations over actions are computed exactly instead of
sampled (Christodoulou 2019, Eq. 10–12), and here they run over the *valid* actions only:
invalid actions have probability 0 (masked logits) and drop out of every sum.

* Soft value of a next state: V(s') = Σ_a π(a|s') [min_j Q̄_j(s', a) − α log π(a|s')]
  (twin target critics Q̄_1, Q̄_2, soft-updated with rate τ).
* Critic loss: Σ_j E[(Q_j(s, a) − (r + γ(1 − done) V(s')))²]; ``done`` includes the step
  limit: the observation carries ``time_frac``, so the limit is part of the MDP and terminal
  for the learner (Pardo et al. 2018), as in :mod:`unav_core.agents.ppo`.
* Actor loss: E_s Σ_a π(a|s) [α log π(a|s) − min_j Q_j(s, a)].
* Temperature: the target entropy of a state is ``target_entropy_scale · log(#valid actions)``
  (the maximum entropy there, scaled; Christodoulou uses 0.98 · log|A| with every action
  valid). Loss α · E_s[H(π(·|s)) − H̄(s)], so α rises while the policy is less random than
  the target and falls otherwise. States with a single valid action have H̄ = 0 = H.

Goals are sampled uniformly (the caller builds the env with a ``UniformSampler``), as in the paper.

Population
----------
``SAC(..., seed=(s_0, …, s_{S−1}))`` trains S independent members at once (see
:mod:`unav_core.agents.population`): the env's ``N`` rows are the members' ``N / S`` rows
each, in member order; every network, the temperature, the replay buffer and the random
streams carry a member axis, and each loss is the sum of the members' own losses. A single
seed is a population of one, so the solo learner and a population member run the same code.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from ..validation import check_fields
from .nets import (
    OBS_KEYS,
    GoalConditionedMLP,
    NetConfig,
    ObsShapes,
    check_finite_reward,
    masked_entropy,
    masked_logits,
    sample_actions,
    to_tensors,
)
from .optim import MemberAdam, flatten_parameters, optimizer_step, stack_row_states
from .population import (
    MemberAxis,
    by_member,
    check_member,
    member_seeds,
    member_slice,
    module_rows,
    stack_members,
    stack_observations,
)


@dataclass(frozen=True)
class SACConfig:
    """Discrete-SAC hyperparameters (paper where given, else Christodoulou 2019 / CleanRL).

    Parameters
    ----------
    learning_rate
        Adam step size of actor, critics and temperature: 3e-4 (paper; Christodoulou).
    gamma
        Discount 0.99 (paper).
    batch_size
        The paper's "batch size 64": **transitions per gradient step** sampled from the replay buffer.
    buffer_size
        Replay capacity in transitions (100,000; 10,000 episodes are a few hundred thousand).
    learning_starts
        Transitions collected with the initial policy before the first gradient step (CleanRL: 2e4 for
        Atari; 2,000 here, the task episodes are short).
    rollout_steps
        Vector-env steps per :meth:`SAC.collect` (each adds N transitions): 1.
    gradient_steps
        Gradient steps per :meth:`SAC.update`: 4, so with 64 envs each transition is drawn
        about 4 times (``gradient_steps × batch_size / (rollout_steps × N)``).
    tau
        Soft target update rate 0.005 (Haarnoja et al. 2018).
    target_entropy_scale
        Target entropy as a fraction of the state's maximum entropy log(#valid actions): 0.5
        (Christodoulou uses 0.98 · log|A|, a nearly uniform policy over the valid roads).
    initial_alpha
        Starting temperature α.
    reward_scale
        Rewards are multiplied by this before they enter the critic targets: 1 (unscaled).
        Measured on an 800 m Erbil crop: at 0.1 (PPO's scale) the per-step entropy bonus
        α·H, summed over the discounted horizon, outweighs the goal bonus, the agent learns to
        keep episodes going instead of finishing them, and success stays at the random level.
    net
        Network sizes (the same φ/ψ as PPO, an MLP core).
    """

    learning_rate: float = 3e-4
    gamma: float = 0.99
    batch_size: int = 64
    buffer_size: int = 100_000
    learning_starts: int = 2_000
    rollout_steps: int = 1
    gradient_steps: int = 4
    tau: float = 0.005
    target_entropy_scale: float = 0.5
    initial_alpha: float = 0.1
    reward_scale: float = 1.0
    net: NetConfig = field(default_factory=NetConfig)

    def __post_init__(self):
        check_fields(self, positive=("learning_rate", "batch_size", "buffer_size", "rollout_steps", "gradient_steps",
                                     "initial_alpha", "reward_scale"), unit=("gamma", "tau", "target_entropy_scale"))


def target_entropy(mask: torch.Tensor, scale: float) -> torch.Tensor:
    """H̄(s) = scale · log(#valid actions of s), per state."""
    return scale * torch.log((mask > 0.5).sum(-1).to(torch.float32))


def _probs_logp(logits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """π and log π of the masked softmax, with log π set to 0 where π = 0 (so 0·log 0 = 0)."""
    logp = torch.log_softmax(logits, -1)
    p = logp.exp()
    return p, logp.masked_fill(p == 0, 0.0)


def soft_target(reward: torch.Tensor, terminated: torch.Tensor, next_logits: torch.Tensor,
                next_q1: torch.Tensor, next_q2: torch.Tensor, *, alpha: torch.Tensor | float,
                gamma: float) -> torch.Tensor:
    """r + γ(1 − terminated) Σ_a π(a|s')[min Q̄(s', a) − α log π(a|s')], over the valid actions of s'."""
    p, logp = _probs_logp(next_logits)
    v_next = (p * (torch.min(next_q1, next_q2) - alpha * logp)).sum(-1)
    return reward + gamma * (1.0 - terminated) * v_next


def actor_loss(logits: torch.Tensor, q1: torch.Tensor, q2: torch.Tensor, *, alpha: torch.Tensor | float
               ) -> torch.Tensor:
    """E_s Σ_a π(a|s)[α log π(a|s) − min Q(s, a)] over the valid actions; states on the
    second-to-last axis, summed over any leading member axis (each member's own mean)."""
    p, logp = _probs_logp(logits)
    return (p * (alpha * logp - torch.min(q1, q2))).sum(-1).mean(-1).sum()


def alpha_loss(log_alpha: torch.Tensor, logits: torch.Tensor, mask: torch.Tensor, *, scale: float
               ) -> torch.Tensor:
    """α · E_s[H(π(·|s)) − H̄(s)] with the per-state target of :func:`target_entropy`; ``log_alpha``
    is a scalar or one per member (``(S,)`` against states ``(S, B)``), summed over members."""
    gap = (masked_entropy(logits) - target_entropy(mask, scale)).detach()
    return (log_alpha.exp()[..., None] * gap).mean(-1).sum()


class _Replay:
    """One circular buffer of transitions per member, one float32 row each: observation fields,
    next-observation fields, action, reward, terminated (so a sampled batch is one gather).
    Every member adds the same number of rows per step, so they share position and size."""

    def __init__(self, shapes: ObsShapes, capacity: int, *, members: int = 1):
        self.shapes, self.capacity, self.members = shapes, capacity, members
        self.dims = {"roads": (shapes.n_slots, shapes.road_features), "ego": (shapes.ego_features,),
                     "goal": (shapes.goal_features,), "action_mask": (shapes.n_actions,)}
        self.obs_width = sum(int(np.prod(d)) for d in self.dims.values())
        self.rows = torch.zeros((members, capacity, 2 * self.obs_width + 3))
        self.pos = 0
        self.size = 0

    def _flat(self, obs: dict[str, np.ndarray], n: int) -> list[np.ndarray]:
        return [np.asarray(obs[k], dtype=np.float32).reshape(n, -1) for k in OBS_KEYS]

    def add(self, obs: dict[str, np.ndarray], next_obs: dict[str, np.ndarray], action: np.ndarray,
            reward: np.ndarray, terminated: np.ndarray) -> None:
        """Add the env's ``S·N`` transitions, rows ``m·N:(m+1)·N`` to member ``m``'s buffer."""
        n = action.shape[0]
        block = np.concatenate([*self._flat(obs, n), *self._flat(next_obs, n), action.reshape(n, 1),
                                reward.reshape(n, 1), terminated.reshape(n, 1)], axis=1, dtype=np.float32)
        per = n // self.members
        idx = (self.pos + np.arange(per)) % self.capacity
        self.rows.numpy()[:, idx] = block.reshape(self.members, per, -1)
        self.pos = (self.pos + per) % self.capacity
        self.size = min(self.size + per, self.capacity)

    def _fields(self, block: torch.Tensor) -> dict[str, torch.Tensor]:
        out, lo = {}, 0
        for k, d in self.dims.items():
            width = int(np.prod(d))
            out[k] = block[..., lo:lo + width].reshape(*block.shape[:-1], *d)
            lo += width
        return out

    def sample(self, rngs: Sequence[np.random.Generator], n: int, batches: int = 1) -> list[tuple]:
        """``batches`` batches of ``n`` transitions per member, drawn uniformly with replacement by
        member ``m``'s own ``rngs[m]``, in one gather (the same draws as ``batches`` calls of one
        batch each); every field has the leading member axis ``(S, n, ...)``."""
        draws = np.stack([rng.integers(0, self.size, size=batches * n) for rng in rngs])
        rows = self.rows[torch.arange(self.members)[:, None], torch.from_numpy(draws)]
        w = self.obs_width
        return [(self._fields(b[..., :w]), self._fields(b[..., w:2 * w]), b[..., 2 * w].long(), b[..., 2 * w + 1],
                 b[..., 2 * w + 2]) for b in rows.view(self.members, batches, n, -1).unbind(1)]

    def state_dict(self) -> dict[str, Any]:
        return {"pos": self.pos, "size": self.size, "rows": self.rows[:, :self.size].clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state["rows"].shape[0] != self.members:
            raise ValueError(f"replay checkpoint holds {state['rows'].shape[0]} members, this learner has "
                             f"{self.members}")
        n = self.size = state["size"]
        self.pos = state["pos"]
        self.rows[:, :n] = state["rows"]


class SAC(MemberAxis):
    """Discrete SAC over a batched navigation env (same interface as :class:`~unav_core.agents.ppo.PPO`).

    Parameters
    ----------
    observation_space
        The env's single-env ``Dict`` observation space.
    num_envs
        N, the batch size of the env (``N / S`` per member).
    config
        Hyperparameters.
    seed
        Seeds initialisation, action sampling and replay sampling; a sequence of S seeds makes
        a population of S members (module docstring).

    Raises
    ------
    ValueError
        If ``num_envs`` is not a multiple of the number of members.
    """

    def __init__(self, observation_space: gym.spaces.Dict, num_envs: int, *, config: SACConfig = SACConfig(),
                 seed: int | Sequence[int] = 0):
        self.observation_space, self.config, self.num_envs = observation_space, config, int(num_envs)
        self.seeds = member_seeds(seed)
        S = self.members = len(self.seeds)
        if self.num_envs % S:
            raise ValueError(f"num_envs ({self.num_envs}) must be a multiple of the population size ({S})")
        self.shapes = ObsShapes.from_space(observation_space)
        n_a = self.shapes.n_actions
        actors, critics = [], []
        for s in self.seeds:  # member m is initialised as a learner of seed s_m alone would be
            torch.manual_seed(s)
            actors.append(GoalConditionedMLP(self.shapes, config.net, n_a, out_std=0.01, members=1))
            critics.append(GoalConditionedMLP(self.shapes, config.net, n_a, out_std=1.0, members=2))  # Q_1, Q_2
        self.actor = stack_members(actors)  # S members
        self.q = stack_members(critics)  # 2S members: (Q_1, Q_2) of member 0, then of member 1, ...
        self.q_target = copy.deepcopy(self.q)
        self.log_alpha = torch.full((S,), float(np.log(config.initial_alpha)), requires_grad=True)
        lr = config.learning_rate
        self.actor_opt = MemberAdam(self.actor.parameters(), lr=lr, rows=S)
        self.q_opt = MemberAdam(self.q.parameters(), lr=lr, rows=2 * S)
        self.alpha_opt = MemberAdam([self.log_alpha], lr=lr, rows=S)
        # Target critics in one flat buffer laid out as q_opt's, so the soft update is one lerp.
        self.target_flat = flatten_parameters(list(self.q_target.parameters()), rows=2 * S)
        self.replay = _Replay(self.shapes, config.buffer_size, members=S)
        self.generators = [torch.Generator().manual_seed(s) for s in self.seeds]
        self.rngs = [np.random.default_rng(s) for s in self.seeds]
        self._obs: dict[str, np.ndarray] | None = None

    def _by_member(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {k: by_member(v, self.members) for k, v in obs.items()}

    def _critics(self, q: GoalConditionedMLP, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Both critics of every member on that member's states ``(S, B, ...)``: ``(S, 2, B, |A|)``."""
        S = self.members
        twin = {k: v.unsqueeze(1).expand(S, 2, *v.shape[1:]).reshape(2 * S, *v.shape[1:]) for k, v in obs.items()}
        out = q(twin, per_member=True)
        return out.view(S, 2, *out.shape[1:])

    def start(self, obs: dict[str, np.ndarray]) -> None:
        """Begin from the env's reset observation."""
        self._obs = obs

    def collect(self, env: gym.vector.VectorEnv) -> list[dict[str, np.ndarray]]:
        """Step the env ``rollout_steps`` times into the replay buffer; return finished-episode infos.

        Raises
        ------
        NonFiniteError
            If the env returns a NaN/inf reward.
        """
        if self._obs is None:
            raise RuntimeError("call start(obs) with the env's reset observation before collect()")
        finished = []
        for _ in range(self.config.rollout_steps):
            obs = self._by_member(to_tensors(self._obs))
            with torch.no_grad():
                logits = masked_logits(self.actor(obs, per_member=True), obs["action_mask"])  # (S, N/S, |A|)
                action = torch.cat([sample_actions(lg, gen) for lg, gen in zip(logits, self.generators)]).numpy()
            next_obs, reward, terminated, truncated, info = env.step(action)
            check_finite_reward(reward)
            done = np.logical_or(terminated, truncated)
            stored_next = next_obs
            if done.any():  # the transition's next state is the finished episode's last observation
                final = info["final_obs"]
                stored_next = {k: np.where(done.reshape(-1, *[1] * (next_obs[k].ndim - 1)), final[k], next_obs[k])
                               for k in OBS_KEYS}
                finished.append(info["episode"])
            scaled = reward.astype(np.float32) * np.float32(self.config.reward_scale)
            self.replay.add(self._obs, stored_next, action, scaled, done)  # the step limit is terminal
            self._obs = next_obs
        return finished

    def update(self) -> dict[str, float]:
        """``gradient_steps`` SAC steps (none before ``learning_starts``); returns mean losses.

        Each loss below is the sum over members of that member's loss; the members' parameters
        are disjoint, so every member gets its own gradient.

        Raises
        ------
        NonFiniteError
            If a loss or gradient norm is NaN/inf (that step is not applied).
        """
        cfg = self.config
        if self.replay.size < cfg.learning_starts:
            return {}
        sums = torch.zeros(4)
        for obs, next_obs, action, reward, terminated in self.replay.sample(self.rngs, cfg.batch_size,
                                                                            cfg.gradient_steps):
            mask, next_mask = obs["action_mask"], next_obs["action_mask"]  # (S, B, |A|)
            alpha = self.log_alpha.exp().detach()[:, None, None]  # α per member
            with torch.no_grad():
                next_q = self._critics(self.q_target, next_obs)
                next_logits = masked_logits(self.actor(next_obs, per_member=True), next_mask)
                target = soft_target(reward, terminated, next_logits, next_q[:, 0], next_q[:, 1], alpha=alpha,
                                     gamma=cfg.gamma)  # (S, B)
            a = action[:, None, :, None].expand(-1, 2, -1, -1)
            q_taken = self._critics(self.q, obs).gather(-1, a).squeeze(-1)  # (S, 2, B): Q_j(s, a)
            q_loss = ((q_taken - target[:, None]) ** 2).mean(-1).sum()  # Σ_members Σ_j E[(Q_j(s, a) − y)²]
            optimizer_step(q_loss, self.q_opt, max_grad_norm=None, what="SAC critic loss")

            logits = masked_logits(self.actor(obs, per_member=True), mask)
            with torch.no_grad():
                q = self._critics(self.q, obs)
            pi_loss = actor_loss(logits, q[:, 0], q[:, 1], alpha=alpha)
            optimizer_step(pi_loss, self.actor_opt, max_grad_norm=None, what="SAC actor loss")

            a_loss = alpha_loss(self.log_alpha, logits.detach(), mask, scale=cfg.target_entropy_scale)
            optimizer_step(a_loss, self.alpha_opt, max_grad_norm=None, what="SAC temperature loss")

            with torch.no_grad():
                self.target_flat.lerp_(self.q_opt.flat, cfg.tau)  # θ̄ ← θ̄ + τ(θ − θ̄), both critics
            sums += torch.stack([q_loss, pi_loss, a_loss, alpha.sum()]).detach() / self.members
        return dict(zip(("q", "actor", "alpha_loss", "alpha"), (sums / cfg.gradient_steps).tolist()))

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue training bit-for-bit (nets, optimisers, RNGs, replay, obs)."""
        nets = ("actor", "q", "q_target", "actor_opt", "q_opt", "alpha_opt", "replay")
        return {**{k: getattr(self, k).state_dict() for k in nets}, "log_alpha": self.log_alpha.detach().clone(),
                "generators": [g.get_state() for g in self.generators],
                "rngs": [rng.bit_generator.state for rng in self.rngs], "obs": self._obs}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`."""
        for k in ("actor", "q", "q_target", "actor_opt", "q_opt", "alpha_opt", "replay"):
            getattr(self, k).load_state_dict(state[k])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        for gen, saved in zip(self.generators, state["generators"], strict=True):
            gen.set_state(saved)
        for rng, saved in zip(self.rngs, state["rngs"], strict=True):
            rng.bit_generator.state = saved
        self._obs = state["obs"]

    def member_state_dict(self, m: int) -> dict[str, Any]:
        """Member ``m``'s part of :meth:`state_dict`: the checkpoint a solo run of its seed would have written."""
        check_member(m, self.members)
        size = self.replay.size
        return {  # the twin critics hold 2 rows per member
            "actor": module_rows(self.actor, m, m + 1), "q": module_rows(self.q, 2 * m, 2 * m + 2),
            "q_target": module_rows(self.q_target, 2 * m, 2 * m + 2),
            "actor_opt": self.actor_opt.rows_state_dict(m, m + 1),
            "q_opt": self.q_opt.rows_state_dict(2 * m, 2 * m + 2),
            "alpha_opt": self.alpha_opt.rows_state_dict(m, m + 1),
            "replay": {"pos": self.replay.pos, "size": size, "rows": self.replay.rows[m:m + 1, :size].clone()},
            "log_alpha": self.log_alpha.detach()[m:m + 1].clone(),
            "generators": [self.generators[m].get_state()], "rngs": [self.rngs[m].bit_generator.state],
            "obs": self._member_obs(m),
        }

    def load_member_state_dicts(self, states: Sequence[dict[str, Any]]) -> None:
        """Load every member from a solo learner's :meth:`state_dict` (e.g. its run's checkpoint), in
        member order: the inverse of :meth:`member_state_dict`.

        Raises
        ------
        ValueError
            If the number of states is not the population's, or the members are at different points
            of training (replay position or optimiser steps differ: they cannot step together).
        """
        self._check_member_states(states)
        points = {(s["replay"]["pos"], s["replay"]["size"], tuple(s["actor_opt"]["steps"])) for s in states}
        if len(points) > 1:
            raise ValueError(f"members are at different points of training (replay position, size, optimiser "
                             f"steps: {sorted(points)}); train them in separate populations")

        def cat(*path: str) -> torch.Tensor:
            return torch.cat([_at(s, path) for s in states])

        def modules(name: str) -> dict[str, torch.Tensor]:
            return {k: cat(name, k) for k in states[0][name]}

        replay = states[0]["replay"]
        obs = stack_observations(states)
        self.load_state_dict({
            **{k: modules(k) for k in ("actor", "q", "q_target")},
            **{k: stack_row_states([s[k] for s in states])
               for k in ("actor_opt", "q_opt", "alpha_opt")},
            "replay": {"pos": replay["pos"], "size": replay["size"], "rows": cat("replay", "rows")},
            "log_alpha": cat("log_alpha"), "generators": [g for s in states for g in s["generators"]],
            "rngs": [r for s in states for r in s["rngs"]], "obs": obs})

    def policy(self, *, greedy: bool = False, seed: int = 0, member: int = 0) -> SACPolicy:
        """A frozen copy of member ``member``'s actor for evaluation (``act(obs, env)``)."""
        check_member(member, self.members)
        return SACPolicy(member_slice(self.actor, member, member + 1), greedy=greedy, seed=seed)


class SACPolicy:
    """Acts with a trained SAC actor (memoryless: ``reset``/``observe`` keep the common interface)."""

    def __init__(self, actor: GoalConditionedMLP, *, greedy: bool = False, seed: int = 0):
        self.actor = copy.deepcopy(actor).eval()  # one member: outputs (1, B, |A|)
        self.greedy = greedy
        self.generator = torch.Generator().manual_seed(seed)

    def reset(self, num_envs: int) -> None:
        """Nothing to reset."""

    def act(self, obs: dict[str, np.ndarray], env: Any = None) -> np.ndarray:
        """Actions for all envs over the valid actions."""
        t = to_tensors(obs)
        with torch.no_grad():
            logits = masked_logits(self.actor(t)[0], t["action_mask"])
            action = logits.argmax(-1) if self.greedy else sample_actions(logits, self.generator)
        return action.numpy()

    def observe(self, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray) -> None:
        """Memoryless."""


def _at(state: dict[str, Any], path: Sequence[str]) -> Any:
    for key in path:
        state = state[key]
    return state
