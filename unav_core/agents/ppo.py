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
transitions alone — GAE over the episode (Eq. 21–22 as one product, :func:`episode_gae`; it ends at its
last step), ``update_epochs`` passes in minibatches of ``episode_minibatch`` transitions (the last one
of a pass holds the rest; with one minibatch no permutation is drawn), each minibatch a gradient step
on the clipped loss (Eq. 23–26), the whole episode replayed for each (the memory's gradient spans it).
Algorithm 1 drives one env, so every world of the env holds one vehicle and each member drives its
own: an *episode-synchronous population*. Every env row drives one episode; a row whose episode has
ended waits (its env is not stepped) until every row's has; then each member learns from its own
episode — one update batched over the member axis (a member whose episode is shorter takes fewer
gradient steps: its minibatches are padded with weight 0 and its Adam rows do not step where it has
none). The policy that acted an episode is the one that learns from it: the policy lag, counted per
episode as gradient steps between acting and learning (``policy_lag`` in the log), is 0. A member has
the parameters, Adam state, advantage normalisation (per episode), gradient-norm clip, action stream,
minibatch order, curriculum and env it would have alone (tested against a solo run). With several
rows per member (a member's env over several worlds) a member learns from its episodes in the order
they ended. The recurrent replay starts every episode from the zero state
(:mod:`unav_core.agents.ppo_episodes`).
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
from .optim import FlatAdam, optimizer_step, stack_row_states
from .policy import PPOPolicy
from .population import (
    by_member,
    check_member,
    member_seeds,
    member_slice,
    module_rows,
    stack_members,
)
from .ppo_config import SCHEDULES, PPOConfig
from .ppo_episodes import (
    Episode,
    EpisodeStore,
    member_replay,
    observation,
    observation_fields,
    pack,
    row_layout,
    transition_columns,
    unpack,
)
from .ppo_loss import episode_gae, gae, ppo_loss

__all__ = ["PPO", "PPOConfig", "SCHEDULES", "check_one_vehicle_per_world", "episode_gae", "gae", "ppo_loss"]

def check_one_vehicle_per_world(env: gym.vector.VectorEnv) -> None:
    """Refuse an env that Algorithm 1's episode schedule cannot drive: one with a world of several vehicles
    (a row waiting for the others must be left unstepped, and a world steps its vehicles together).

    Raises
    ------
    ValueError
        Naming the worlds' sizes and what to build instead.
    """
    sizes = [part.num_envs for part in getattr(env, "envs", [env])]
    if any(size != 1 for size in sizes):
        raise ValueError(f"PPOConfig.schedule='episode' (Algorithm 1) drives one vehicle per world; this env's worlds "
                         f"have {sizes}: build each member's env with num_envs=1 (a MultiWorldVectorEnv to train "
                         "several members or worlds at once)")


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
    collected_env_steps
        Env steps of each member's rows in the last :meth:`collect`.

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
        self.optimizer = FlatAdam(self.net.parameters(), lr=config.learning_rate, eps=1e-5, rows=S)
        self.generators = [torch.Generator().manual_seed(s) for s in self.seeds]
        self.rngs = [np.random.default_rng(s) for s in self.seeds]
        self._obs: dict[str, np.ndarray] | None = None
        self._begin_episodes()
        self.collected_env_steps = [0] * S
        if config.schedule == "episode":
            self._layout = row_layout(self.shapes)
            self._width = max(b for _, b in self._layout.values())
            self._state_size = config.net.core_dim if config.use_lstm else 0
            self.store = EpisodeStore(self.num_envs, self._width, self._state_size if config.bptt_steps else 0)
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
        self.collected_env_steps = [cfg.rollout_steps * self.num_envs // self.members] * self.members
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
        return finished

    def _collect_episodes(self, env: gym.vector.VectorEnv) -> list[dict[str, np.ndarray]]:
        """Episode schedule (Algorithm 1, lines 7–18, every row at once): step until every row's episode has
        ended, a row whose episode has ended waiting for the others; keep each episode's transitions."""
        check_one_vehicle_per_world(env)
        active = np.ones(self.num_envs, dtype=bool)
        n = self.num_envs // self.members
        finished, steps = [], np.zeros(self.num_envs, dtype=np.int64)
        while active.any():
            acted_at = np.repeat(np.asarray(self.optimizer.row_steps, dtype=float), n)
            step, info = self._act_step(env, active)
            self.store.add(pack(transition_columns(step), 1)[0], step["state"], acted_at, active)
            steps += active
            if step["done"].any():
                self._finished += self.store.pop(step["done"])
                finished.append(info["episode"])
                active &= ~step["done"]
        self.collected_env_steps = steps.reshape(self.members, -1).sum(-1).tolist()
        return finished

    # ------------------------------------------------------------------ update
    def update(self, *, max_episodes: int | Sequence[int] | None = None) -> dict[str, float]:
        """PPO update(s) on what the last :meth:`collect` gathered; returns mean loss terms (over the
        minibatches and members), ``updates``, the number of PPO updates each member made (1 per rollout,
        or 1 per finished episode), and ``policy_lag``: the mean over the transitions learned from of the
        gradient steps taken between the policy that acted a transition and the one entering its
        update (0 under the rollout schedule and Algorithm 1's episode schedule with one row per member;
        with several, a row's episode waits for the updates on its member's episodes that ended before).

        Parameters
        ----------
        max_episodes
            Episode schedule: update each member on at most this many of its finished episodes (one
            count, or one per member), in the order they ended (the rest lie past the training budget
            and are dropped); ``None``: all.

        Raises
        ------
        NonFiniteError
            If a loss or a gradient norm is NaN/inf (that minibatch's step is not applied).
        """
        names = ("total", "policy", "value", "entropy", "approx_kl", "clip_fraction")
        if self.config.schedule == "rollout":  # one policy acted the whole rollout
            sums, n_mb = self._update_rollout()
            return dict(zip(names, (sums / max(n_mb, 1)).tolist())) | {"updates": 1.0, "policy_lag": 0.0}
        n = self.num_envs // self.members
        limits = [max_episodes] * self.members if max_episodes is None or isinstance(max_episodes, int) \
            else list(max_episodes)
        own = [[e for e in self._finished if e.row // n == m] for m in range(self.members)]  # in the order they ended
        own = [episodes if limit is None else episodes[:max(limit, 0)] for episodes, limit in zip(own, limits)]
        self._finished = []
        sums, n_mb, lag_sum, lag_steps = torch.zeros(6), 0, 0.0, 0
        for k in range(max((len(e) for e in own), default=0)):  # each member's k-th episode, all at once
            batch = [episodes[k] if k < len(episodes) else None for episodes in own]
            steps_now = self.optimizer.row_steps
            for m, episode in enumerate(batch):
                if episode is not None:
                    lag_sum += (steps_now[m] - episode.acted_at) * len(episode)
                    lag_steps += len(episode)
            s, k_mb = self._update_members(batch)
            sums, n_mb = sums + s, n_mb + k_mb
        updates = max((len(e) for e in own), default=0)
        return dict(zip(names, (sums / max(n_mb, 1)).tolist())) | {"updates": float(updates),
                                                                   "policy_lag": lag_sum / max(lag_steps, 1)}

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

    def _update_members(self, episodes: list[Episode | None]) -> tuple[torch.Tensor, int]:
        """Algorithm 1, lines 19–20, for every member on its own episode (``None``: that member has none and
        does not change); returns the summed loss terms (means over the members stepping) and gradient steps."""
        cfg, S = self.config, self.members
        lengths = [len(e) if e is not None else 0 for e in episodes]
        T = max(lengths)
        valid = torch.arange(T).unsqueeze(0) < torch.tensor(lengths).unsqueeze(1)  # (S, T)
        rows = torch.zeros(S, T, self._width)
        for m, episode in enumerate(episodes):
            if episode is not None:
                rows[m, :len(episode)] = episode.rows
        col = unpack(rows, self._layout, self.shapes)
        advantages, returns = episode_gae(col["reward"], col["value"], valid, gamma=cfg.gamma,
                                          lam=cfg.gae_lambda)  # Eq. 21–22 over each member's episode
        if cfg.norm_adv:  # per member, over its episode
            w = valid.float()
            count = w.sum(-1, keepdim=True).clamp(min=1.0)
            mean = (advantages * w).sum(-1, keepdim=True) / count
            std = ((((advantages - mean) * w) ** 2).sum(-1, keepdim=True) / count).sqrt()
            advantages = (advantages - mean) / (std + 1e-8)
        targets = {"action": col["action"].long(), "logp": col["logp"], "ret": returns, "adv": advantages}
        replay = member_replay(episodes, cfg.bptt_steps, self._width, self._state_size)
        rcol = unpack(replay.rows, self._layout, self.shapes)
        plan = [self._minibatches(m, t) for m, t in enumerate(lengths)]  # each member's gradient steps
        member = torch.arange(S).unsqueeze(1)
        sums, n_steps = torch.zeros(6), 0
        for g in range(max(len(p) for p in plan)):
            active = [g < len(p) for p in plan]
            size = max(len(p[g]) for p, on in zip(plan, active) if on)
            steps = torch.zeros(S, size, dtype=torch.int64)
            weights = torch.zeros(S, size)
            for m, (p, on) in enumerate(zip(plan, active)):
                if on:
                    steps[m, :len(p[g])] = p[g]
                    weights[m, :len(p[g])] = 1.0
            # the whole episode replayed (the memory's gradient spans it), the loss on the minibatch's steps
            logits, values = self.net.replay(observation(rcol), rcol["prev_action"].long(), rcol["prev_reward"],
                                             None, replay.h0)
            at = replay.position[steps]
            mb = {k: v[member, steps] for k, v in targets.items()}
            sums += self._gradient_step(logits[member, at], values[member, at], mb, mb["adv"], weights=weights,
                                        active=active)
            n_steps += 1
        return sums, n_steps

    def _minibatches(self, m: int, T: int) -> list[torch.Tensor]:
        """Member ``m``'s minibatches of an update on its episode of ``T`` steps (none for 0): ``update_epochs``
        passes, each in its own order (member ``m``'s minibatch RNG; no order needed for one minibatch), cut
        into minibatches of ``episode_minibatch`` steps (sorted)."""
        cfg, plan = self.config, []
        for _ in range(cfg.update_epochs if T else 0):
            order = self.rngs[m].permutation(T) if cfg.episode_minibatch < T else np.arange(T)
            plan += [torch.from_numpy(np.sort(order[lo:lo + cfg.episode_minibatch]))
                     for lo in range(0, T, cfg.episode_minibatch)]
        return plan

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
            "net": module_rows(self.net, m, m + 1), "optimizer": self.optimizer.rows_state_dict(m, m + 1),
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
            If the number of states is not the population's.
        """
        if len(states) != self.members:
            raise ValueError(f"got {len(states)} member states for a population of {self.members}")

        def cat(key: str) -> Any:
            parts = [s[key] for s in states]
            return np.concatenate(parts) if isinstance(parts[0], np.ndarray) else torch.cat(parts)

        self.load_state_dict({
            "net": {k: torch.cat([s["net"][k] for s in states]) for k in states[0]["net"]},
            "optimizer": stack_row_states([s["optimizer"] for s in states]),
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
