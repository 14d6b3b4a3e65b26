"""The rollout schedule (``PPOConfig.schedule = "rollout"``, CleanRL's): the N envs step T times, then one
PPO update on those N × T transitions (:mod:`unav_core.agents.ppo` for the whole algorithm)."""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
import torch

from ..nets import to_tensors
from .learner import LOSS_TERMS, PPO
from .loss import gae
from .storage import RolloutStorage, observation, unpack


class RolloutPPO(PPO):
    """PPO on rollouts of ``rollout_steps`` steps of every env, truncated BPTT over ``bptt_steps``;
    arguments as :class:`~unav_core.agents.ppo.learner.PPO`'s."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        cfg = self.config
        self.storage = RolloutStorage(self.shapes, cfg.rollout_steps, self.num_envs,
                                      cfg.net.core_dim if cfg.use_lstm else 0, cfg.sequence_steps)

    def collect(self, env: gym.vector.VectorEnv) -> list[dict[str, np.ndarray]]:
        """Step the env ``rollout_steps`` times (Algorithm 1, lines 7–18, for N envs at once); return the
        ``info["episode"]`` dicts of steps where episodes ended.

        Raises
        ------
        NonFiniteError
            If the env returns a NaN/inf reward.
        """
        self._check_started()
        T = self.config.rollout_steps
        self.collected_env_steps = [T * self.num_envs // self.members] * self.members
        finished = []
        for t in range(T):
            step, info = self._act_step(env)
            self.storage.record(t, step)
            if step["done"].any():
                finished.append(info["episode"])
        with torch.no_grad():
            self._next_value = self._net_step(to_tensors(self._obs))[1]  # V(s_T), GAE's bootstrap
        return finished

    def update(self, *, max_episodes: int | Sequence[int] | None = None) -> dict[str, float]:
        """One PPO update on the last rollout (``max_episodes`` is the episode schedule's; one policy acted
        the whole rollout, so the policy lag is 0).

        Raises
        ------
        NonFiniteError
            If a loss or a gradient norm is NaN/inf (that minibatch's step is not applied).
        """
        cfg, S, buf = self.config, self.members, self.storage
        advantages, returns = gae(buf.rewards, buf.values, buf.dones, self._next_value,
                                  gamma=cfg.gamma, lam=cfg.gae_lambda)  # Eq. 21–22
        sequences = buf.sequences(advantages, returns, S)  # truncated BPTT: sequences of L steps
        sums, n_steps = torch.zeros(len(LOSS_TERMS)), 0
        for _ in range(cfg.update_epochs):
            for rows, h0 in sequences.minibatches(self.rngs, cfg.batch_size):  # each member its own order
                col = unpack(rows, sequences.layout, self.shapes)
                logits, values = self.net.replay(observation(col), col["prev_action"].long(), col["prev_reward"],
                                                 col["keep"].view(S, sequences.length, -1), h0)
                adv = col["adv"]
                if cfg.norm_adv:  # per member, over its minibatch
                    adv = (adv - adv.mean(-1, keepdim=True)) / (adv.std(-1, keepdim=True) + 1e-8)
                sums += self._gradient_step(logits, values, col, adv)  # Eq. 20, 23–26, one Adam step
                n_steps += 1
        return dict(zip(LOSS_TERMS, (sums / max(n_steps, 1)).tolist())) | {"updates": 1.0, "policy_lag": 0.0}
