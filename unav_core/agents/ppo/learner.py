"""The part of PPO both schedules share: the networks and optimiser of S members, acting, one
clipped-PPO gradient step (Eq. 20, 23–26), checkpoints and members (the schedules:
:mod:`unav_core.agents.ppo.rollout`, :mod:`unav_core.agents.ppo.episode`; the whole algorithm:
:mod:`unav_core.agents.ppo`)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from ..nets import (
    ActorCritic,
    ObsShapes,
    check_finite_reward,
    masked_entropy,
    sample_actions,
    to_tensors,
)
from ..optim import MemberAdam, optimizer_step, stack_row_states
from ..policy import PPOPolicy
from ..population import (
    MemberAxis,
    by_member,
    check_member,
    member_seeds,
    member_slice,
    module_rows,
    stack_members,
    stack_observations,
)
from .config import PPOConfig
from .loss import ppo_loss

LOSS_TERMS: tuple[str, ...] = ("total", "policy", "value", "entropy", "approx_kl", "clip_fraction")
"""The loss terms an update reports (means over its minibatches and members)."""


class PPO(MemberAxis, ABC):
    """A PPO learner (LSTM or MLP core) over a batched navigation env; one learner or a population.

    The schedules subclass it with their ``collect`` and ``update`` (:class:`~unav_core.agents.ppo.RolloutPPO`,
    :class:`~unav_core.agents.ppo.EpisodePPO`; :func:`~unav_core.agents.ppo.make_ppo` picks one).

    Parameters
    ----------
    observation_space
        The env's single-env ``Dict`` observation space.
    num_envs
        N, the batch size of the env (``N / S`` per member).
    config
        Hyperparameters (default :class:`PPOConfig`'s).
    seed
        Seeds network initialisation, action sampling and minibatch order. A sequence of S seeds
        makes a population of S members (:mod:`unav_core.agents.ppo`).

    Attributes
    ----------
    collected_env_steps
        Env steps of each member's rows in the last ``collect``.

    Raises
    ------
    ValueError
        If ``num_envs`` is not a multiple of the number of members.
    """

    def __init__(self, observation_space: gym.spaces.Dict, num_envs: int, *, config: PPOConfig | None = None,
                 seed: int | Sequence[int] = 0):
        config = config if config is not None else PPOConfig()
        self.observation_space, self.config, self.num_envs = observation_space, config, int(num_envs)
        self.seeds = member_seeds(seed)
        S = self.members = len(self.seeds)
        if self.num_envs % S:
            raise ValueError(f"num_envs ({self.num_envs}) must be a multiple of the population size ({S})")
        self.shapes = ObsShapes.from_space(observation_space)
        nets = []
        for s in self.seeds:  # member m is initialised as a learner of seed s_m alone would be
            torch.manual_seed(s)
            nets.append(ActorCritic(self.shapes, config.net, use_lstm=config.use_lstm))
        self.net = stack_members(nets)
        self.optimizer = MemberAdam(self.net.parameters(), lr=config.learning_rate, eps=1e-5, rows=S)
        self.generators = [torch.Generator().manual_seed(s) for s in self.seeds]
        self.rngs = [np.random.default_rng(s) for s in self.seeds]
        self._obs: dict[str, np.ndarray] | None = None
        self._begin_episodes()
        self.collected_env_steps = [0] * S

    @abstractmethod
    def collect(self, env: gym.vector.VectorEnv) -> list[dict[str, np.ndarray]]:
        """Step the env as the schedule says; return the ``info["episode"]`` dicts of steps where episodes ended."""

    @abstractmethod
    def update(self, *, max_episodes: int | Sequence[int] | None = None) -> dict[str, float]:
        """PPO update(s) on what the last :meth:`collect` gathered; returns the mean :data:`LOSS_TERMS`,
        ``updates`` (PPO updates each member made) and ``policy_lag`` (the schedule says how it is counted)."""

    def _by_member(self, x: torch.Tensor) -> torch.Tensor:
        """Rows ``(N, ...)`` of the env, member by member, as ``(S, N / S, ...)``."""
        return by_member(x, self.members)

    def _check_started(self) -> None:
        if self._obs is None:
            raise RuntimeError("call start(obs) with the env's reset observation before collect()")

    # ------------------------------------------------------------------ acting
    def start(self, obs: dict[str, np.ndarray]) -> None:
        """Begin from the env's reset observation: zero state, no previous action (all episodes start)."""
        self._obs = obs
        self._begin_episodes()

    def _begin_episodes(self) -> None:
        """Every env at an episode's start: zero LSTM state, no previous action or reward."""
        self._state = self.net.initial_state(self.num_envs // self.members)
        self._prev_action = torch.full((self.num_envs,), -1, dtype=torch.int64)
        self._prev_reward = torch.zeros(self.num_envs)
        self._starts = np.ones(self.num_envs, dtype=bool)

    def _net_step(self, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, tuple]:
        """The network's step on the env's rows: logits ``(N, |A|)``, values ``(N,)``, state ``(S, N / S, H)``."""
        logits, value, state = self.net.step({k: self._by_member(v) for k, v in obs.items()},
                                             self._by_member(self._prev_action), self._by_member(self._prev_reward),
                                             self._state)
        return logits.reshape(self.num_envs, -1), value.reshape(-1), state

    def _act_step(self, env: gym.vector.VectorEnv, active: np.ndarray | None = None
                  ) -> tuple[dict[str, Any], dict[str, Any]]:
        """One vector step: act, step the env, carry the state on; returns the transition and the env's info.

        The transition holds the step's inputs (``obs``, ``prev_action``, ``prev_reward``,
        ``starts``, the LSTM ``state`` entering it, ``(N, H)`` each) and outcome (``action``,
        ``logp``, ``value``, scaled ``reward``, ``done``). ``active`` (bool ``(N,)``, episode schedule):
        the rows that step; the others wait where they are (env not stepped, no action drawn for a
        member none of whose rows steps) and report ``done`` False.
        """
        obs = to_tensors(self._obs)
        step = {"obs": obs, "prev_action": self._prev_action, "prev_reward": self._prev_reward,
                "starts": self._starts, "state": tuple(s.reshape(self.num_envs, -1) for s in self._state)}
        waiting = active is not None and not active.all()
        acting = [True] * self.members if not waiting else active.reshape(self.members, -1).any(-1).tolist()
        with torch.no_grad():
            logits, value, state = self._net_step(obs)
            action = torch.cat([sample_actions(lg, gen) if on else torch.zeros(len(lg), dtype=torch.int64)
                                for lg, gen, on in zip(self._by_member(logits), self.generators, acting)])
            logp = torch.log_softmax(logits, -1).gather(-1, action.unsqueeze(-1)).squeeze(-1)
        if waiting:
            next_obs, reward, terminated, truncated, info = env.step_rows(action.numpy(), active)
        else:
            next_obs, reward, terminated, truncated, info = env.step(action.numpy())
        check_finite_reward(reward)
        reward_t = torch.as_tensor(reward, dtype=torch.float32) * self.config.reward_scale
        done = np.logical_or(terminated, truncated)  # the step limit is terminal (time_frac is observed)
        keep = torch.from_numpy(~done)
        member_keep = self._by_member(keep).unsqueeze(-1)
        state = tuple(s * member_keep for s in state)  # reset h, c at episode starts
        prev_action, prev_reward = torch.where(keep, action, -1), torch.where(keep, reward_t, 0.0)
        if waiting:  # the waiting rows keep their state, inputs and observation
            moved = torch.from_numpy(active)
            state = tuple(torch.where(self._by_member(moved).unsqueeze(-1), new, old)
                          for new, old in zip(state, self._state))
            prev_action = torch.where(moved, prev_action, self._prev_action)
            prev_reward = torch.where(moved, prev_reward, self._prev_reward)
            done = np.where(active, done, self._starts)
            next_obs = {k: np.where(active.reshape(-1, *[1] * (v.ndim - 1)), v, self._obs[k])
                        for k, v in next_obs.items()}
        self._state, self._prev_action, self._prev_reward = state, prev_action, prev_reward
        self._starts, self._obs = done, next_obs
        if waiting:
            done = done & active
        return step | {"action": action, "logp": logp, "value": value, "reward": reward_t, "done": done}, info

    # ------------------------------------------------------------------ learning
    def _gradient_step(self, logits: torch.Tensor, values: torch.Tensor, col: dict[str, torch.Tensor],
                       adv: torch.Tensor, *, weights: torch.Tensor | None = None,
                       active: Sequence[bool] | None = None) -> torch.Tensor:
        """One clipped-PPO gradient step (Eq. 20, 23–26) on every member's minibatch (``(S, M)`` inputs,
        0/1 ``weights`` where the minibatches are padded): the members' losses summed (their parameters are
        disjoint, so each gets its own gradient), each member's gradient clipped by its own norm; only the
        ``active`` members step. Returns the loss terms, means over the members stepping."""
        cfg = self.config
        new_logp = torch.log_softmax(logits, -1).gather(-1, col["action"].long().unsqueeze(-1)).squeeze(-1)
        loss = ppo_loss(new_logp, col["logp"], adv, values, col["ret"], masked_entropy(logits),
                        clip_coef=cfg.clip_coef, vf_coef=cfg.vf_coef, ent_coef=cfg.ent_coef, weights=weights)
        optimizer_step(loss.total.sum(), self.optimizer, max_grad_norm=cfg.max_grad_norm, what="PPO loss",
                       active=active)
        terms = torch.stack([loss.total, loss.policy, loss.value, loss.entropy, loss.approx_kl,
                             loss.clip_fraction]).detach()
        if active is None:
            return terms.mean(-1)
        on = torch.tensor(active, dtype=terms.dtype)
        return (terms * on).sum(-1) / on.sum()

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue training bit-for-bit (nets, Adam, RNGs, acting state, episodes in flight)."""
        state = {
            "net": self.net.state_dict(), "optimizer": self.optimizer.state_dict(),
            "generators": [g.get_state() for g in self.generators],
            "rngs": [rng.bit_generator.state for rng in self.rngs],
            "obs": self._obs, "state": self._state, "prev_action": self._prev_action,
            "prev_reward": self._prev_reward, "starts": self._starts,
        }
        return state  # under the episode schedule no episode is in flight between collect/update pairs

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`."""
        self.net.load_state_dict(state["net"])
        self.optimizer.load_state_dict(state["optimizer"])
        for gen, saved in zip(self.generators, state["generators"], strict=True):
            gen.set_state(saved)
        for rng, saved in zip(self.rngs, state["rngs"], strict=True):
            rng.bit_generator.state = saved
        self._obs, self._state = state["obs"], state["state"]
        self._prev_action, self._prev_reward, self._starts = state["prev_action"], state["prev_reward"], state["starts"]

    def member_state_dict(self, m: int) -> dict[str, Any]:
        """Member ``m``'s part of :meth:`state_dict`: the checkpoint a solo run of its seed would have written."""
        check_member(m, self.members)
        if self.members == 1:
            return self.state_dict()
        n = self.num_envs // self.members
        rows = slice(m * n, (m + 1) * n)
        return {
            "net": module_rows(self.net, m, m + 1), "optimizer": self.optimizer.rows_state_dict(m, m + 1),
            "generators": [self.generators[m].get_state()], "rngs": [self.rngs[m].bit_generator.state],
            "obs": self._member_obs(m),
            "state": tuple(s[m:m + 1].clone() for s in self._state), "prev_action": self._prev_action[rows].clone(),
            "prev_reward": self._prev_reward[rows].clone(), "starts": self._starts[rows].copy(),
        }

    def load_member_state_dicts(self, states: Sequence[dict[str, Any]]) -> None:
        """Load every member from a solo learner's :meth:`state_dict` (e.g. its run's checkpoint), in
        member order: the inverse of :meth:`member_state_dict`.

        Raises
        ------
        ValueError
            If the number of states is not the population's.
        """
        self._check_member_states(states)

        def cat(key: str) -> Any:
            parts = [s[key] for s in states]
            return np.concatenate(parts) if isinstance(parts[0], np.ndarray) else torch.cat(parts)

        self.load_state_dict({
            "net": {k: torch.cat([s["net"][k] for s in states]) for k in states[0]["net"]},
            "optimizer": stack_row_states([s["optimizer"] for s in states]),
            "generators": [g for s in states for g in s["generators"]],
            "rngs": [r for s in states for r in s["rngs"]],
            "obs": stack_observations(states),
            "state": tuple(torch.cat([s["state"][i] for s in states]) for i in range(2)),
            **{k: cat(k) for k in ("prev_action", "prev_reward", "starts")},
        })

    def policy(self, *, greedy: bool = False, seed: int = 0, member: int = 0) -> PPOPolicy:
        """A frozen copy of member ``member``'s current policy for evaluation (``act(obs, env)``)."""
        check_member(member, self.members)
        return PPOPolicy(member_slice(self.net, member, member + 1), greedy=greedy, seed=seed,
                         reward_scale=self.config.reward_scale)
