"""Algorithm 1's schedule (``PPOConfig.schedule = "episode"``, lines 7–20): one PPO update per finished
episode, on that episode's transitions alone, every member of a population on its own episode at once
(:mod:`unav_core.agents.ppo` for the whole algorithm)."""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
import torch

from .learner import LOSS_TERMS, PPO
from .loss import episode_gae
from .storage import Episode, EpisodeStore, member_replay, observation, pack, row_layout, transition_columns, unpack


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


class EpisodePPO(PPO):
    """PPO updated after every episode (an episode-synchronous population: each member drives its own
    episode, a finished row waits for the others); arguments as :class:`~unav_core.agents.ppo.learner.PPO`'s."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        cfg = self.config
        self._layout = row_layout(self.shapes)
        self._width = max(b for _, b in self._layout.values())
        self._state_size = cfg.net.core_dim if cfg.use_lstm else 0
        self.store = EpisodeStore(self.num_envs, self._width, self._state_size if cfg.bptt_steps else 0)
        self._finished: list[Episode] = []

    def collect(self, env: gym.vector.VectorEnv) -> list[dict[str, np.ndarray]]:
        """Step until every row's episode has ended (Algorithm 1, lines 7–18, every row at once), a row whose
        episode has ended waiting for the others; keep each episode's transitions; return the
        ``info["episode"]`` dicts of steps where episodes ended.

        Raises
        ------
        NonFiniteError
            If the env returns a NaN/inf reward.
        ValueError
            If a world of ``env`` holds several vehicles (:func:`check_one_vehicle_per_world`).
        """
        self._check_started()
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

    def update(self, *, max_episodes: int | Sequence[int] | None = None) -> dict[str, float]:
        """One PPO update per finished episode of each member (Algorithm 1, lines 19–20), in the order they
        ended; returns the mean loss terms, ``updates`` (per member) and ``policy_lag``: the mean over the
        transitions learned from of the gradient steps between the policy that acted a transition and the
        one entering its update (0 with one row per member; with several, a row's episode waits for the
        updates on its member's episodes that ended before).

        Parameters
        ----------
        max_episodes
            Update each member on at most this many of its finished episodes (one count, or one per member);
            the rest lie past the training budget and are dropped. ``None``: all.

        Raises
        ------
        NonFiniteError
            If a loss or a gradient norm is NaN/inf (that minibatch's step is not applied).
        """
        own = self._take_finished(max_episodes)
        sums, n_steps, lag_sum, lag_steps = torch.zeros(len(LOSS_TERMS)), 0, 0.0, 0
        for k in range(max((len(e) for e in own), default=0)):  # each member's k-th episode, all at once
            batch = [episodes[k] if k < len(episodes) else None for episodes in own]
            for m, episode in enumerate(batch):
                if episode is not None:
                    lag_sum += (self.optimizer.row_steps[m] - episode.acted_at) * len(episode)
                    lag_steps += len(episode)
            s, k_steps = self._update_members(batch)
            sums, n_steps = sums + s, n_steps + k_steps
        updates = max((len(e) for e in own), default=0)
        return dict(zip(LOSS_TERMS, (sums / max(n_steps, 1)).tolist())) | {"updates": float(updates),
                                                                          "policy_lag": lag_sum / max(lag_steps, 1)}

    def _take_finished(self, max_episodes: int | Sequence[int] | None) -> list[list[Episode]]:
        """Each member's finished episodes, in the order they ended, at most ``max_episodes`` of them."""
        n = self.num_envs // self.members
        limits = [max_episodes] * self.members if max_episodes is None or isinstance(max_episodes, int) \
            else list(max_episodes)
        own = [[e for e in self._finished if e.row // n == m] for m in range(self.members)]
        self._finished = []
        return [episodes if limit is None else episodes[:max(limit, 0)] for episodes, limit in zip(own, limits)]

    def _update_members(self, episodes: list[Episode | None]) -> tuple[torch.Tensor, int]:
        """Algorithm 1, lines 19–20, for every member on its own episode (``None``: that member has none and
        does not change); returns the summed loss terms (means over the members stepping) and gradient steps."""
        cfg = self.config
        targets = self._targets(episodes)  # GAE (Eq. 21–22) over each member's episode
        replay = member_replay(episodes, cfg.bptt_steps, self._width, self._state_size)
        rcol = unpack(replay.rows, self._layout, self.shapes)
        plan = [self._minibatches(m, len(e) if e is not None else 0) for m, e in enumerate(episodes)]
        member = torch.arange(self.members).unsqueeze(1)
        sums, n_steps = torch.zeros(len(LOSS_TERMS)), 0
        for g in range(max(len(p) for p in plan)):  # update_epochs passes of minibatches, all members at once
            steps, weights, active = _padded_minibatch(plan, g)
            # the whole episode replayed (the memory's gradient spans it), the loss on the minibatch's steps
            logits, values = self.net.replay(observation(rcol), rcol["prev_action"].long(), rcol["prev_reward"],
                                             None, replay.h0)
            at = replay.position[steps]
            mb = {k: v[member, steps] for k, v in targets.items()}
            sums += self._gradient_step(logits[member, at], values[member, at], mb, mb["adv"], weights=weights,
                                        active=active)  # Eq. 20, 23–26, one Adam step of the members in it
            n_steps += 1
        return sums, n_steps

    def _targets(self, episodes: list[Episode | None]) -> dict[str, torch.Tensor]:
        """Per member ``(S, T)``: the actions, their log-probabilities, GAE's returns and advantages over its
        episode (Eq. 21–22; normalised per member over its episode), 0 past an episode's end."""
        cfg = self.config
        lengths = [len(e) if e is not None else 0 for e in episodes]
        T = max(lengths)
        valid = torch.arange(T).unsqueeze(0) < torch.tensor(lengths).unsqueeze(1)  # (S, T)
        rows = torch.zeros(self.members, T, self._width)
        for m, episode in enumerate(episodes):
            if episode is not None:
                rows[m, :len(episode)] = episode.rows
        col = unpack(rows, self._layout, self.shapes)
        advantages, returns = episode_gae(col["reward"], col["value"], valid, gamma=cfg.gamma, lam=cfg.gae_lambda)
        if cfg.norm_adv:  # per member, over its episode
            w = valid.float()
            count = w.sum(-1, keepdim=True).clamp(min=1.0)
            mean = (advantages * w).sum(-1, keepdim=True) / count
            std = ((((advantages - mean) * w) ** 2).sum(-1, keepdim=True) / count).sqrt()
            advantages = (advantages - mean) / (std + 1e-8)
        return {"action": col["action"].long(), "logp": col["logp"], "ret": returns, "adv": advantages}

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


def _padded_minibatch(plan: list[list[torch.Tensor]], g: int) -> tuple[torch.Tensor, torch.Tensor, list[bool]]:
    """Gradient step ``g`` of every member's ``plan``: the steps ``(S, M)`` (padded with step 0), their 0/1
    weights and which members step at all (a member with fewer steps in its plan sits this one out)."""
    active = [g < len(p) for p in plan]
    size = max(len(p[g]) for p, on in zip(plan, active) if on)
    steps = torch.zeros(len(plan), size, dtype=torch.int64)
    weights = torch.zeros(len(plan), size)
    for m, (p, on) in enumerate(zip(plan, active)):
        if on:
            steps[m, :len(p[g])] = p[g]
            weights[m, :len(p[g])] = 1.0
    return steps, weights, active
