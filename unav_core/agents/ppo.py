"""PPO for the navigation env: Curriculum LSTM-PPO, PPO-LSTM, PPO (MLP) and the ablations.

One learner with switches, not copies (paper Table 3 and Table 8; the methods' full settings,
the as-written switches included, are in :mod:`unav_core.study.methods`):

================================  ============  =========================================
configuration                     ``use_lstm``  what the caller builds into the env
================================  ============  =========================================
Curriculum LSTM-PPO (proposed)    True          ``CurriculumSampler`` over D(g)
PPO-LSTM, without curriculum      True          ``UniformSampler``
PPO (MLP, uniform goals)          False         ``UniformSampler``
without LSTM                      False         ``CurriculumSampler``
distance-only difficulty          True          ``CurriculumSampler`` over D = d only
no reward shaping                 True          ``RewardConfig`` with shaping off
================================  ============  =========================================

The algorithm reads top to bottom as in CleanRL's ``ppo_atari_lstm.py``, with the paper's
equation numbers where each quantity is computed: GAE (Eq. 21–22) in :func:`gae`, the ratio
(Eq. 20), clipped policy objective (Eq. 23), value loss (Eq. 24), entropy term (Eq. 25) and
total loss (Eq. 26) in :func:`ppo_loss`.

Acting: the N envs step together; the LSTM state is carried between steps and zeroed where an
episode ends (Algorithm 1, line 9). The step limit is terminal for the learner (no bootstrap from
the final observation): the observation carries ``time_frac`` (time-aware PPO, Pardo et al. 2018);
bootstrapping there would tell the critic that waiting out the clock leads on to more value.

Population
----------
``PPO(..., seed=(s_0, …, s_{S−1}))`` trains S independent members at once (rollout schedule;
:mod:`unav_core.agents.population`): the env's N rows are the members' N / S rows each, in member
order; the network has a member axis (:class:`~unav_core.agents.nets.ActorCritic`), and each member
has its own action stream, minibatch order, advantage normalisation and gradient-norm clip. The loss
of a gradient step is the sum of the members' own losses over disjoint parameters, and Adam is
elementwise, so each member takes the step it would take alone. A single seed is a population of
one: the solo learner and a population member run the same code.

Two update schedules (``PPOConfig.schedule``)
---------------------------------------------
``"rollout"`` (default; CleanRL's): the N envs step T times (``rollout_steps``), then one update
on those N × T transitions. Truncated BPTT: each env's T steps are cut into sequences of
``bptt_steps`` steps (``bptt_steps = 0``: one sequence of T steps), each replayed from the LSTM
state stored at its first step during the rollout — an episode cut by the rollout boundary
continues from the state it had there. Minibatches hold ``batch_size`` whole sequences, replayed
time-major in one :func:`~unav_core.agents.lstm.masked_lstm` call (state zeroed at episode starts
inside a sequence, as the rollout did); inputs and targets sit in one matrix (a minibatch is one gather).

``"episode"`` (Algorithm 1, lines 7–20): one PPO update per finished episode, on that episode's
transitions alone — GAE over the episode (Eq. 21–22; it ends at its last step), ``update_epochs``
passes in minibatches of ``episode_minibatch`` transitions (the last one of a pass holds the
rest), each minibatch a gradient step on the clipped loss (Eq. 23–26). Vectorised form: the N envs
step together; after each vector step, every episode that ended in it gets its update, in env
order, before the next vector step. So #updates = #finished episodes and each update has the
gradient steps Algorithm 1's sequential loop gives that episode (``update_epochs ×
ceil(T / episode_minibatch)``): the ratio of updates and gradient steps to episodes is
Algorithm 1's exactly. What differs is policy lag: an episode in flight while others' updates land
was driven partly by older policies (its stored log-probs are theirs, so Eq. 20's ratio is taken
against the behaviour policy, as PPO defines it); Algorithm 1's one env drives each episode with one
policy. Advantages are normalised per episode (a minibatch may hold one transition). The recurrent
replay starts every episode from the zero state (:mod:`unav_core.agents.ppo_episodes`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from .nets import (
    OBS_KEYS,
    ActorCritic,
    ObsShapes,
    check_finite_reward,
    masked_entropy,
    sample_actions,
    to_tensors,
)
from .optim import FlatAdam, optimizer_step
from .policy import PPOPolicy
from .population import (
    by_member,
    check_member,
    member_seeds,
    member_slice,
    module_rows,
    optimizer_rows,
    stack_members,
    stack_optimizer_states,
)
from .ppo_config import SCHEDULES, PPOConfig
from .ppo_episodes import (
    Episode,
    EpisodeStore,
    episode_replay,
    observation,
    observation_fields,
    pack,
    row_layout,
    transition_columns,
    unpack,
)
from .ppo_loss import gae, ppo_loss

__all__ = ["PPO", "PPOConfig", "SCHEDULES", "gae", "ppo_loss"]

class PPO:
    """The PPO learner (LSTM or MLP core) over a batched navigation env; one learner or a population.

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
        makes a population of S members (rollout schedule only; module docstring).

    Attributes
    ----------
    collected_steps
        Vector steps of the last :meth:`collect` (under the episode schedule: until an episode ended).

    Raises
    ------
    ValueError
        If ``num_envs`` is not a multiple of the number of members, or several members are asked
        for under the episode schedule.
    """

    def __init__(self, observation_space: gym.spaces.Dict, num_envs: int, *, config: PPOConfig | None = None,
                 seed: int | Sequence[int] = 0):
        config = config if config is not None else PPOConfig()
        self.observation_space, self.config, self.num_envs = observation_space, config, int(num_envs)
        self.seeds = member_seeds(seed)
        S = self.members = len(self.seeds)
        if self.num_envs % S:
            raise ValueError(f"num_envs ({self.num_envs}) must be a multiple of the population size ({S})")
        if S > 1 and config.schedule == "episode":
            raise ValueError("the episode schedule trains one learner per run: give one seed")
        self.shapes = ObsShapes.from_space(observation_space)
        nets = []
        for s in self.seeds:  # member m is initialised as a learner of seed s_m alone would be
            torch.manual_seed(s)
            nets.append(ActorCritic(self.shapes, config.net, use_lstm=config.use_lstm))
        self.net = stack_members(nets)
        self.optimizer = FlatAdam(self.net.parameters(), lr=config.learning_rate, eps=1e-5, members=S)
        self.generators = [torch.Generator().manual_seed(s) for s in self.seeds]
        self.rngs = [np.random.default_rng(s) for s in self.seeds]
        self._obs: dict[str, np.ndarray] | None = None
        self._begin_episodes()
        self.collected_steps = 0
        if config.schedule == "episode":
            self._layout = row_layout(self.shapes)
            width = max(b for _, b in self._layout.values())
            self._state_size = config.net.core_dim if config.use_lstm else 0
            self.store = EpisodeStore(self.num_envs, width, self._state_size if config.bptt_steps else 0)
            self._finished: list[Episode] = []
        else:
            self._alloc()

    def _alloc(self) -> None:
        T, N = self.config.rollout_steps, self.num_envs
        self.buf_obs = {k: torch.zeros((T, N, *shape)) for k, shape in observation_fields(self.shapes).items()}
        self.buf_prev_action = torch.zeros((T, N), dtype=torch.int64)
        self.buf_prev_reward = torch.zeros((T, N))
        self.buf_starts = np.zeros((T, N), dtype=bool)
        self.buf_actions = torch.zeros((T, N), dtype=torch.int64)
        self.buf_logp = torch.zeros((T, N))
        self.buf_values = torch.zeros((T, N))
        self.buf_rewards = torch.zeros((T, N))
        self.buf_dones = torch.zeros((T, N))
        h = self.config.net.core_dim if self.config.use_lstm else 0
        C = T // self.config.sequence_steps
        self.buf_h = (torch.zeros((C, N, h)), torch.zeros((C, N, h)))

    def _by_member(self, x: torch.Tensor) -> torch.Tensor:
        """Rows ``(N, ...)`` of the env, member by member, as ``(S, N / S, ...)``."""
        return by_member(x, self.members)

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

    def _act_step(self, env: gym.vector.VectorEnv) -> tuple[dict[str, Any], dict[str, Any]]:
        """One vector step: act, step the env, carry the state on; returns the transition and the env's info.

        The transition holds the step's inputs (``obs``, ``prev_action``, ``prev_reward``,
        ``starts``, the LSTM ``state`` entering it, ``(N, H)`` each) and outcome (``action``,
        ``logp``, ``value``, scaled ``reward``, ``done``).
        """
        obs = to_tensors(self._obs)
        step = {"obs": obs, "prev_action": self._prev_action, "prev_reward": self._prev_reward,
                "starts": self._starts, "state": tuple(s.reshape(self.num_envs, -1) for s in self._state)}
        with torch.no_grad():
            logits, value, state = self._net_step(obs)
            action = torch.cat([sample_actions(lg, gen) for lg, gen in
                                zip(self._by_member(logits), self.generators)])  # each member its own stream
            logp = torch.log_softmax(logits, -1).gather(-1, action.unsqueeze(-1)).squeeze(-1)
        next_obs, reward, terminated, truncated, info = env.step(action.numpy())
        check_finite_reward(reward)
        reward_t = torch.as_tensor(reward, dtype=torch.float32) * self.config.reward_scale
        done = np.logical_or(terminated, truncated)  # the step limit is terminal (time_frac is observed)
        keep = torch.from_numpy(~done)
        member_keep = self._by_member(keep).unsqueeze(-1)
        self._state = tuple(s * member_keep for s in state)  # reset h, c at episode starts
        self._prev_action = torch.where(keep, action, -1)
        self._prev_reward = torch.where(keep, reward_t, 0.0)
        self._starts = done
        self._obs = next_obs
        return step | {"action": action, "logp": logp, "value": value, "reward": reward_t, "done": done}, info

    def collect(self, env: gym.vector.VectorEnv) -> list[dict[str, np.ndarray]]:
        """Step the env (a rollout of T steps, or under the episode schedule until an episode ends);
        return the ``info["episode"]`` dicts of steps where episodes ended.

        Raises
        ------
        NonFiniteError
            If the env returns a NaN/inf reward.
        """
        if self._obs is None:
            raise RuntimeError("call start(obs) with the env's reset observation before collect()")
        if self.config.schedule == "episode":
            return self._collect_episodes(env)
        cfg = self.config
        L = cfg.sequence_steps
        finished = []
        for t in range(cfg.rollout_steps):
            step, info = self._act_step(env)
            if t % L == 0:  # stored state each replayed sequence starts from (truncated BPTT)
                for stored, s in zip(self.buf_h, step["state"]):
                    stored[t // L] = s
            for k in OBS_KEYS:
                self.buf_obs[k][t] = step["obs"][k]
            self.buf_prev_action[t] = step["prev_action"]
            self.buf_prev_reward[t] = step["prev_reward"]
            self.buf_starts[t] = step["starts"]
            self.buf_actions[t], self.buf_logp[t], self.buf_values[t] = step["action"], step["logp"], step["value"]
            self.buf_rewards[t] = step["reward"]
            self.buf_dones[t] = torch.from_numpy(step["done"].astype(np.float32))
            if step["done"].any():
                finished.append(info["episode"])
        with torch.no_grad():
            self._next_value = self._net_step(to_tensors(self._obs))[1]
        self.collected_steps = cfg.rollout_steps
        return finished

    def _collect_episodes(self, env: gym.vector.VectorEnv) -> list[dict[str, np.ndarray]]:
        """Episode schedule: step until at least one episode has ended; keep every env's transitions."""
        finished, self.collected_steps = [], 0
        while not self._finished:
            step, info = self._act_step(env)
            self.collected_steps += 1
            self.store.add(pack(transition_columns(step), 1)[0], step["state"], gradient_steps=self.optimizer.steps)
            if step["done"].any():
                self._finished += self.store.pop(step["done"])
                finished.append(info["episode"])
        return finished

    # ------------------------------------------------------------------ update
    def update(self, *, max_episodes: int | None = None) -> dict[str, float]:
        """PPO update(s) on what the last :meth:`collect` gathered; returns mean loss terms (over the
        minibatches and members), ``updates``, the number of PPO updates made (1 per rollout, or 1
        per finished episode), and ``policy_lag``: the mean over the transitions learned from of the
        gradient steps taken between the policy that acted a transition and the one entering its
        update (0 under the rollout schedule and under Algorithm 1's one env; the vectorised episode
        schedule's other episodes' updates land while an episode is in flight).

        Parameters
        ----------
        max_episodes
            Episode schedule: update on at most this many of the finished episodes, in the order
            they ended (the rest lie past the training budget and are dropped); ``None``: all.

        Raises
        ------
        NonFiniteError
            If a loss or a gradient norm is NaN/inf (that minibatch's step is not applied).
        """
        if self.config.schedule == "episode":
            episodes = self._finished if max_episodes is None else self._finished[:max(max_episodes, 0)]
            sums, n_mb, n_updates = torch.zeros(6), 0, len(episodes)
            lag_sum, steps = 0.0, 0
            for episode in episodes:  # in the order they ended: env order within a vector step
                lag_sum += (self.optimizer.steps - episode.acted_at) * len(episode)
                steps += len(episode)
                s, n = self._update_episode(episode)
                sums, n_mb = sums + s, n_mb + n
            self._finished = []
            lag = lag_sum / max(steps, 1)
        else:
            (sums, n_mb), n_updates, lag = self._update_rollout(), 1, 0.0  # one policy acted the whole rollout
        names = ("total", "policy", "value", "entropy", "approx_kl", "clip_fraction")
        return dict(zip(names, (sums / max(n_mb, 1)).tolist())) | {"updates": float(n_updates), "policy_lag": lag}

    def _update_rollout(self) -> tuple[torch.Tensor, int]:
        """The rollout schedule's update on the last rollout; returns summed loss terms and minibatches."""
        cfg = self.config
        T, S = cfg.rollout_steps, self.members
        n = self.num_envs // S
        advantages, returns = gae(self.buf_rewards, self.buf_values, self.buf_dones, self._next_value,
                                  gamma=cfg.gamma, lam=cfg.gae_lambda)
        # Cut every env's T steps into C = T / L sequences of L = sequence_steps; member s's sequence
        # q = c·n + j holds steps c·L .. c·L+L−1 of its env j and starts from the LSTM state stored there.
        L = cfg.sequence_steps
        C = T // L
        Q = C * n
        keep = torch.from_numpy(~self.buf_starts).float()
        keep.view(C, L, -1)[:, 0] = 1.0  # a sequence's first step continues its stored state
        columns = {**self.buf_obs, "prev_action": self.buf_prev_action, "prev_reward": self.buf_prev_reward,
                   "action": self.buf_actions, "logp": self.buf_logp, "adv": advantages, "ret": returns,
                   "keep": keep}
        # One float matrix per member, row q·L + l = step l of sequence q, so a minibatch is one gather.
        data, layout = pack(columns, 2)
        data = data.view(C, L, S, n, -1).permute(2, 0, 3, 1, 4).reshape(S, Q * L, -1)
        h0 = tuple(h.view(C, S, n, -1).transpose(0, 1).reshape(S, Q, -1) for h in self.buf_h)
        member = torch.arange(S).unsqueeze(1)
        sums, n_mb = torch.zeros(6), 0
        for _ in range(cfg.update_epochs):
            orders = [rng.permutation(Q) for rng in self.rngs]  # each member its own minibatch order
            for lo in range(0, Q, cfg.batch_size):
                seqs = torch.from_numpy(np.stack([np.sort(order[lo:lo + cfg.batch_size]) for order in orders]))
                B = seqs.shape[1]
                rows = (seqs.unsqueeze(1) * L + torch.arange(L).view(1, L, 1)).view(S, L * B)  # time-major
                col = unpack(data[member, rows], layout, self.shapes)
                logits, values = self.net.replay(observation(col), col["prev_action"].long(), col["prev_reward"],
                                                 col["keep"].view(S, L, B), (h0[0][member, seqs], h0[1][member, seqs]))
                adv = col["adv"]
                if cfg.norm_adv:  # per member, over its minibatch
                    adv = (adv - adv.mean(-1, keepdim=True)) / (adv.std(-1, keepdim=True) + 1e-8)
                sums += self._gradient_step(logits, values, col, adv)
                n_mb += 1
        return sums, n_mb

    def _update_episode(self, episode: Episode) -> tuple[torch.Tensor, int]:
        """Algorithm 1, lines 19–20, on one finished episode; returns summed loss terms and minibatches."""
        cfg = self.config
        T = len(episode)
        col = unpack(episode.rows, self._layout, self.shapes)
        dones = torch.zeros(T, 1)
        dones[-1] = 1.0  # the episode ends at its last step (terminal, or the step limit: terminal too)
        advantages, returns = gae(col["reward"].unsqueeze(1), col["value"].unsqueeze(1), dones, torch.zeros(1),
                                  gamma=cfg.gamma, lam=cfg.gae_lambda)  # Eq. 21–22 over this episode
        advantages, returns = advantages[:, 0], returns[:, 0]
        if cfg.norm_adv:
            advantages = (advantages - advantages.mean()) / (advantages.std(unbiased=False) + 1e-8)
        targets = {"action": col["action"], "logp": col["logp"], "ret": returns}
        replay = episode_replay(episode, cfg.bptt_steps, self._state_size)
        rcol = {k: v.unsqueeze(0) for k, v in unpack(replay.rows, self._layout, self.shapes).items()}  # 1 member
        h0 = tuple(h.unsqueeze(0) for h in replay.h0)
        sums, n_mb = torch.zeros(6), 0
        for _ in range(cfg.update_epochs):
            order = self.rngs[0].permutation(T)
            for lo in range(0, T, cfg.episode_minibatch):
                steps = torch.from_numpy(np.sort(order[lo:lo + cfg.episode_minibatch]))
                # the whole episode replayed (the memory's gradient spans it), the loss on the minibatch's steps
                logits, values = self.net.replay(observation(rcol), rcol["prev_action"].long(), rcol["prev_reward"],
                                                 None, h0)
                rows = replay.position[steps]
                mb_targets = {k: v[steps].unsqueeze(0) for k, v in targets.items()}
                sums += self._gradient_step(logits[:, rows], values[:, rows], mb_targets,
                                            advantages[steps].unsqueeze(0))
                n_mb += 1
        return sums, n_mb

    def _gradient_step(self, logits: torch.Tensor, values: torch.Tensor, col: dict[str, torch.Tensor],
                       adv: torch.Tensor) -> torch.Tensor:
        """One clipped-PPO gradient step (Eq. 20, 23–26) on every member's minibatch (``(S, M)`` inputs):
        the members' losses summed (their parameters are disjoint, so each gets its own gradient), each
        member's gradient clipped by its own norm. Returns the loss terms, means over the members."""
        cfg = self.config
        new_logp = torch.log_softmax(logits, -1).gather(-1, col["action"].long().unsqueeze(-1)).squeeze(-1)
        loss = ppo_loss(new_logp, col["logp"], adv, values, col["ret"], masked_entropy(logits),
                        clip_coef=cfg.clip_coef, vf_coef=cfg.vf_coef, ent_coef=cfg.ent_coef)
        optimizer_step(loss.total.sum(), self.optimizer, max_grad_norm=cfg.max_grad_norm, what="PPO loss")
        return torch.stack([loss.total, loss.policy, loss.value, loss.entropy, loss.approx_kl,
                            loss.clip_fraction]).detach().mean(-1)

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
        if self.config.schedule == "episode":
            state["store"] = self.store.state_dict()
            state["finished"] = [(e.rows, e.states, e.acted_at) for e in self._finished]
        return state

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
        if self.config.schedule == "episode":
            self.store.load_state_dict(state["store"])
            self._finished = [Episode(*episode) for episode in state["finished"]]

    def member(self, m: int) -> PPO:
        """Member ``m`` as a learner of its own (population of one) in exactly its current state:
        continuing it alone continues that member."""
        solo = PPO(self.observation_space, self.num_envs // self.members, config=self.config, seed=self.seeds[m])
        solo.load_state_dict(self.member_state_dict(m))
        return solo

    def member_state_dict(self, m: int) -> dict[str, Any]:
        """Member ``m``'s part of :meth:`state_dict`: the checkpoint a solo run of its seed would have written."""
        check_member(m, self.members)
        if self.members == 1:
            return self.state_dict()
        n = self.num_envs // self.members
        rows = slice(m * n, (m + 1) * n)
        return {
            "net": module_rows(self.net, m, m + 1), "optimizer": optimizer_rows(self.optimizer, m, m + 1),
            "generators": [self.generators[m].get_state()], "rngs": [self.rngs[m].bit_generator.state],
            "obs": None if self._obs is None else {k: v[rows].copy() for k, v in self._obs.items()},
            "state": tuple(s[m:m + 1].clone() for s in self._state), "prev_action": self._prev_action[rows].clone(),
            "prev_reward": self._prev_reward[rows].clone(), "starts": self._starts[rows].copy(),
        }

    def load_member_state_dicts(self, states: Sequence[dict[str, Any]]) -> None:
        """Load every member from a solo learner's :meth:`state_dict` (e.g. its run's checkpoint), in
        member order: the inverse of :meth:`member_state_dict`.

        Raises
        ------
        ValueError
            If the number of states is not the population's, or the members are at different points
            of training (optimiser steps differ: they cannot step together).
        """
        if len(states) != self.members:
            raise ValueError(f"got {len(states)} member states for a population of {self.members}")
        steps = sorted({s["optimizer"]["steps"] for s in states})
        if len(steps) > 1:
            raise ValueError(f"members are at different points of training (optimiser steps {steps}); "
                             "train them in separate populations")

        def cat(key: str) -> Any:
            parts = [s[key] for s in states]
            return np.concatenate(parts) if isinstance(parts[0], np.ndarray) else torch.cat(parts)

        self.load_state_dict({
            "net": {k: torch.cat([s["net"][k] for s in states]) for k in states[0]["net"]},
            "optimizer": stack_optimizer_states([s["optimizer"] for s in states], self.optimizer),
            "generators": [g for s in states for g in s["generators"]],
            "rngs": [r for s in states for r in s["rngs"]],
            "obs": None if states[0]["obs"] is None else
            {k: np.concatenate([s["obs"][k] for s in states]) for k in states[0]["obs"]},
            "state": tuple(torch.cat([s["state"][i] for s in states]) for i in range(2)),
            **{k: cat(k) for k in ("prev_action", "prev_reward", "starts")},
        })

    def policy(self, *, greedy: bool = False, seed: int = 0, member: int = 0) -> PPOPolicy:
        """A frozen copy of member ``member``'s current policy for evaluation (``act(obs, env)``)."""
        check_member(member, self.members)
        return PPOPolicy(member_slice(self.net, member, member + 1), greedy=greedy, seed=seed,
                         reward_scale=self.config.reward_scale)
