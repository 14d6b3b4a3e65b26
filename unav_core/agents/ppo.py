"""PPO for the navigation env: Curriculum LSTM-PPO, PPO-LSTM, PPO (MLP) and the ablations.

One learner with switches, not copies (paper Table 3 and Table 8):

================================  ============  =========================================
configuration                     ``use_lstm``  what the caller builds into the env
================================  ============  =========================================
Curriculum LSTM-PPO (proposed)    True          ``CurriculumSampler`` over D(g)
PPO-LSTM (= without curriculum)   True          ``UniformSampler``
PPO (MLP, uniform goals)          False         ``UniformSampler``
without LSTM                      False         ``CurriculumSampler``
distance-only difficulty          True          ``CurriculumSampler`` over D = d only
no reward shaping                 True          ``RewardConfig`` with shaping off
================================  ============  =========================================

The algorithm reads top to bottom as in CleanRL's ``ppo_atari_lstm.py``, with the paper's
equation numbers where each quantity is computed: GAE (Eq. 21–22) in :func:`gae`, the ratio
(Eq. 20), clipped policy objective (Eq. 23), value loss (Eq. 24), entropy term (Eq. 25) and
total loss (Eq. 26) in :func:`ppo_loss`.

Rollout: the N envs of the batched env step T times (``rollout_steps``); the LSTM state is
carried between steps and zeroed where an episode ends (Algorithm 1, line 9). The step limit
is part of the MDP: the observation carries ``time_frac`` (steps / limit), so reaching the
limit is a terminal transition for the learner — no bootstrap from the final observation
(time-aware PPO, Pardo et al. 2018, "Time limits in reinforcement learning"). Bootstrapping
there would tell the critic that waiting out the clock leads on to more value.

Update (truncated BPTT): each env's T steps are cut into sequences of ``bptt_steps`` steps;
each sequence is replayed from the LSTM state stored at its first step during the rollout.
Minibatches hold ``batch_size`` whole sequences, replayed time-major in one
:func:`~unav_core.agents.nets.masked_lstm` call that zeroes the state at episode starts inside a
sequence, as the rollout did (not a Python loop over sequences or padded segments). The rollout's
inputs and targets sit in one float matrix, so a minibatch is one gather.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from ..validation import check_fields
from .nets import (
    OBS_KEYS,
    ActorCritic,
    NetConfig,
    ObsShapes,
    check_finite_reward,
    masked_entropy,
    sample_actions,
    to_tensors,
)
from .optim import FlatAdam, optimizer_step


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters: the paper's where it gives them, else CleanRL's / the PPO paper's.

    Parameters
    ----------
    use_lstm
        Memory core: LSTM (Eq. 11–17) or a memoryless tanh layer (PPO, "without LSTM").
    learning_rate
        Adam step size: 3e-4 (paper, training configuration), constant.
    gamma
        Discount γ = 0.99 (paper).
    batch_size
        The paper's "batch size 64": **sequences per minibatch** — a sequence is
        ``bptt_steps`` consecutive steps of one env, so a minibatch holds ``64 × bptt_steps``
        transitions; a rollout of N envs has ``N × rollout_steps / bptt_steps`` sequences.
    rollout_steps
        T, steps per env per rollout: 32 (CleanRL uses 128 with 8 envs; with 64 envs 32 keeps
        a rollout at about 2,000 transitions and episodes last about 10–60 steps).
    bptt_steps
        L, the truncated-BPTT length: 8. Each sequence is replayed from the LSTM state
        stored at its first step during the rollout (zeros after an episode start), with
        the state reset at episode starts inside it. With 64 envs this gives 4 minibatches
        per epoch, 16 gradient steps per rollout — CleanRL's ``ppo_atari_lstm`` ratio of
        gradient steps to transitions (16 per 1,024) within a factor of two.
    gae_lambda
        λ of GAE (Eq. 22): 0.95 (PPO paper; CleanRL).
    clip_coef
        ε of Eq. 23: 0.2 (PPO paper; CleanRL ``ppo.py``).
    update_epochs
        Passes over each rollout: 4 (CleanRL).
    ent_coef
        C₂ of Eq. 26: 0.01 (PPO paper Atari; CleanRL).
    vf_coef
        C₁ of Eq. 26: 0.5 (CleanRL) on the plain squared error of Eq. 24.
    max_grad_norm
        Global gradient-norm clip: 0.5 (CleanRL).
    norm_adv
        Normalise advantages per minibatch (CleanRL).
    reward_scale
        Rewards are multiplied by this before they enter GAE, the value target and the LSTM
        input r_{t-1}: 0.1 maps the env's goal bonus and collision penalty (10) to 1, the
        scale PPO's defaults assume (CleanRL clips Atari rewards to ±1). Measured on an
        800 m Erbil crop: unscaled, the value loss dominates the shared network's gradient
        and LSTM-PPO collapses to waiting; scaled, it learns (episode returns in the log
        stay in the env's units).
    net
        Network sizes.
    """

    use_lstm: bool = True
    learning_rate: float = 3e-4
    gamma: float = 0.99
    batch_size: int = 64
    rollout_steps: int = 32
    bptt_steps: int = 8
    gae_lambda: float = 0.95
    clip_coef: float = 0.2
    update_epochs: int = 4
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    norm_adv: bool = True
    reward_scale: float = 0.1
    net: NetConfig = field(default_factory=NetConfig)

    def __post_init__(self):
        check_fields(self, positive=("learning_rate", "batch_size", "rollout_steps", "bptt_steps", "update_epochs",
                                     "max_grad_norm", "reward_scale"), unit=("gamma", "gae_lambda"))
        if self.rollout_steps % self.bptt_steps:
            raise ValueError(f"PPOConfig.rollout_steps ({self.rollout_steps}) must be a multiple of "
                             f"bptt_steps ({self.bptt_steps})")


def gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, next_value: torch.Tensor, *,
        gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation over a ``(T, N)`` rollout; returns ``(A_t, R̂_t)``.

    ``dones[t]`` is 1 where the episode ended at step t (terminated, or at the step limit,
    which is terminal for the learner: see the module docstring); ``next_value`` is V(s_T) of the state after
    the rollout. The paper's Eq. 21–22 are the standard GAE of Schulman et al. (2016),
    written here in its recursive form: the sum over l of (γλ)^l δ_{t+l}.
    """
    T = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    last = torch.zeros_like(next_value)
    for t in reversed(range(T)):
        v_next = next_value if t == T - 1 else values[t + 1]
        nonterminal = 1.0 - dones[t]
        delta = rewards[t] + gamma * v_next * nonterminal - values[t]  # Eq. 21: δ_t = R_t + γV(s_{t+1}) − V(s_t)
        last = delta + gamma * lam * nonterminal * last  # Eq. 22: A_t = Σ_l (γλ)^l δ_{t+l}
        advantages[t] = last
    return advantages, advantages + values  # R̂_t = A_t + V(s_t), the value target of Eq. 24


@dataclass(frozen=True)
class PPOLoss:
    """The terms of Eq. 26 for one minibatch (tensors; ``total`` carries the graph)."""

    total: torch.Tensor
    policy: torch.Tensor
    value: torch.Tensor
    entropy: torch.Tensor
    approx_kl: torch.Tensor
    clip_fraction: torch.Tensor


def ppo_loss(new_logp: torch.Tensor, old_logp: torch.Tensor, advantages: torch.Tensor, values: torch.Tensor,
             returns: torch.Tensor, entropy: torch.Tensor, *, clip_coef: float, vf_coef: float,
             ent_coef: float) -> PPOLoss:
    """PPO loss terms (Eq. 20, 23–26) for a flat minibatch."""
    log_ratio = new_logp - old_logp
    ratio = log_ratio.exp()  # Eq. 20: r_t(θ) = π_θ(a_t|s_t,g) / π_θold(a_t|s_t,g)
    l_policy = torch.min(ratio * advantages,
                         torch.clamp(ratio, 1 - clip_coef, 1 + clip_coef) * advantages).mean()  # Eq. 23
    l_value = ((values - returns) ** 2).mean()  # Eq. 24: E[(V_θ(s_t,g) − R̂_t)²]
    l_entropy = -entropy.mean()  # Eq. 25: −E[H(π_θ(·|s_t,g))]
    total = -l_policy + vf_coef * l_value + ent_coef * l_entropy  # Eq. 26
    with torch.no_grad():
        approx_kl = ((ratio - 1) - log_ratio).mean()  # Schulman's low-variance KL estimator
        clip_fraction = ((ratio - 1).abs() > clip_coef).float().mean()
    return PPOLoss(total, l_policy, l_value, l_entropy, approx_kl, clip_fraction)


class PPO:
    """The PPO learner (LSTM or MLP core) over a batched navigation env.

    Parameters
    ----------
    observation_space
        The env's single-env ``Dict`` observation space.
    num_envs
        N, the batch size of the env.
    config
        Hyperparameters.
    seed
        Seeds network initialisation, action sampling and minibatch order.
    """

    def __init__(self, observation_space: gym.spaces.Dict, num_envs: int, *, config: PPOConfig = PPOConfig(),
                 seed: int = 0):
        self.config, self.num_envs = config, int(num_envs)
        self.shapes = ObsShapes.from_space(observation_space)
        torch.manual_seed(seed)
        self.net = ActorCritic(self.shapes, config.net, use_lstm=config.use_lstm)
        self.optimizer = FlatAdam(self.net.parameters(), lr=config.learning_rate, eps=1e-5)
        self.generator = torch.Generator().manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self._obs: dict[str, np.ndarray] | None = None
        self._alloc()

    def _alloc(self) -> None:
        T, N = self.config.rollout_steps, self.num_envs
        spaces = {"roads": (self.shapes.n_slots, self.shapes.road_features), "ego": (self.shapes.ego_features,),
                  "goal": (self.shapes.goal_features,), "action_mask": (self.shapes.n_actions,)}
        self.buf_obs = {k: torch.zeros((T, N, *spaces[k])) for k in OBS_KEYS}
        self.buf_prev_action = torch.zeros((T, N), dtype=torch.int64)
        self.buf_prev_reward = torch.zeros((T, N))
        self.buf_starts = np.zeros((T, N), dtype=bool)
        self.buf_actions = torch.zeros((T, N), dtype=torch.int64)
        self.buf_logp = torch.zeros((T, N))
        self.buf_values = torch.zeros((T, N))
        self.buf_rewards = torch.zeros((T, N))
        self.buf_dones = torch.zeros((T, N))
        h = self.config.net.core_dim if self.config.use_lstm else 0
        C = T // self.config.bptt_steps
        self.buf_h = (torch.zeros((C, N, h)), torch.zeros((C, N, h)))

    # ------------------------------------------------------------------ rollout
    def start(self, obs: dict[str, np.ndarray]) -> None:
        """Begin from the env's reset observation: zero state, no previous action (all episodes start)."""
        self._obs = obs
        self._state = self.net.initial_state(self.num_envs)
        self._prev_action = torch.full((self.num_envs,), -1, dtype=torch.int64)
        self._prev_reward = torch.zeros(self.num_envs)
        self._starts = np.ones(self.num_envs, dtype=bool)

    def collect(self, env: gym.vector.VectorEnv) -> list[dict[str, np.ndarray]]:
        """Run one rollout of T steps; return the ``info["episode"]`` dicts of steps where episodes ended.

        Raises
        ------
        NonFiniteError
            If the env returns a NaN/inf reward.
        """
        if self._obs is None:
            raise RuntimeError("call start(obs) with the env's reset observation before collect()")
        cfg = self.config
        finished = []
        for t in range(cfg.rollout_steps):
            if t % cfg.bptt_steps == 0:  # stored state each replayed sequence starts from (truncated BPTT)
                for stored, s in zip(self.buf_h, self._state):
                    stored[t // cfg.bptt_steps] = s[0]
            obs = to_tensors(self._obs)
            for k in OBS_KEYS:
                self.buf_obs[k][t] = obs[k]
            self.buf_prev_action[t] = self._prev_action
            self.buf_prev_reward[t] = self._prev_reward
            self.buf_starts[t] = self._starts
            with torch.no_grad():
                logits, value, state = self.net.step(obs, self._prev_action, self._prev_reward, self._state)
                action = sample_actions(logits, self.generator)
                logp = torch.log_softmax(logits, -1).gather(-1, action.unsqueeze(-1)).squeeze(-1)
            next_obs, reward, terminated, truncated, info = env.step(action.numpy())
            check_finite_reward(reward)
            reward_t = torch.as_tensor(reward, dtype=torch.float32) * cfg.reward_scale
            done = np.logical_or(terminated, truncated)  # the step limit is terminal (time_frac is observed)
            self.buf_actions[t], self.buf_logp[t], self.buf_values[t] = action, logp, value
            self.buf_rewards[t] = reward_t
            self.buf_dones[t] = torch.from_numpy(done.astype(np.float32))
            keep = torch.from_numpy(~done)
            self._state = tuple(s * keep.view(1, -1, 1) for s in state)  # reset h, c at episode starts
            self._prev_action = torch.where(keep, action, -1)
            self._prev_reward = torch.where(keep, reward_t, 0.0)
            self._starts = done
            self._obs = next_obs
            if done.any():
                finished.append(info["episode"])
        with torch.no_grad():
            _, self._next_value, _ = self.net.step(to_tensors(self._obs), self._prev_action, self._prev_reward,
                                                   self._state)
        return finished

    # ------------------------------------------------------------------ update
    def update(self) -> dict[str, float]:
        """PPO update on the last rollout; returns mean loss terms.

        Raises
        ------
        NonFiniteError
            If a loss or the gradient norm is NaN/inf (that minibatch's step is not applied).
        """
        cfg = self.config
        T, N = cfg.rollout_steps, self.num_envs
        advantages, returns = gae(self.buf_rewards, self.buf_values, self.buf_dones, self._next_value,
                                  gamma=cfg.gamma, lam=cfg.gae_lambda)
        # Cut every env's T steps into C = T / L sequences of L = bptt_steps; sequence q = c·N + n
        # holds steps c·L .. c·L+L−1 of env n and starts from the LSTM state stored there.
        L = cfg.bptt_steps
        C, S = T // L, (T // L) * N
        keep = torch.from_numpy(~self.buf_starts).float()
        keep.view(C, L, N)[:, 0] = 1.0  # a sequence's first step continues its stored state
        columns = {"roads": self.buf_obs["roads"].flatten(2), **{k: self.buf_obs[k] for k in OBS_KEYS[1:]},
                   "prev_action": self.buf_prev_action, "prev_reward": self.buf_prev_reward,
                   "action": self.buf_actions, "logp": self.buf_logp, "adv": advantages, "ret": returns,
                   "keep": keep}
        # One float matrix, row q·L + l = step l of sequence q, so a minibatch is one gather.
        data = torch.cat([v.reshape(T, N, -1).float() for v in columns.values()], -1)
        data = data.view(C, L, N, -1).transpose(1, 2).reshape(S * L, -1)
        bounds = np.cumsum([0] + [v.reshape(T, N, -1).shape[-1] for v in columns.values()])
        cols = dict(zip(columns, zip(bounds[:-1], bounds[1:])))
        h0 = tuple(s.reshape(S, -1) for s in self.buf_h)
        k_slots, f_road = self.shapes.n_slots, self.shapes.road_features
        sums = torch.zeros(6)
        n_mb = 0
        for _ in range(cfg.update_epochs):
            order = self.rng.permutation(S)
            for lo in range(0, S, cfg.batch_size):
                seqs = torch.from_numpy(np.sort(order[lo:lo + cfg.batch_size]))
                B = seqs.numel()
                mb = data[(seqs * L + torch.arange(L).unsqueeze(1)).view(-1)]  # (L·B, F), row l·B + b
                col = {name: mb[:, a] if b == a + 1 else mb[:, a:b] for name, (a, b) in cols.items()}
                obs = {"roads": col["roads"].view(L * B, k_slots, f_road), **{k: col[k] for k in OBS_KEYS[1:]}}
                logits, values = self.net.replay(obs, col["prev_action"].long(), col["prev_reward"],
                                                 col["keep"].view(L, B), (h0[0][seqs], h0[1][seqs]))
                new_logp = torch.log_softmax(logits, -1).gather(-1, col["action"].long().unsqueeze(-1)).squeeze(-1)
                adv = col["adv"]
                if cfg.norm_adv:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                loss = ppo_loss(new_logp, col["logp"], adv, values, col["ret"], masked_entropy(logits),
                                clip_coef=cfg.clip_coef, vf_coef=cfg.vf_coef, ent_coef=cfg.ent_coef)
                optimizer_step(loss.total, self.optimizer, max_grad_norm=cfg.max_grad_norm, what="PPO loss")
                sums += torch.stack([loss.total, loss.policy, loss.value, loss.entropy, loss.approx_kl,
                                     loss.clip_fraction]).detach()
                n_mb += 1
        names = ("total", "policy", "value", "entropy", "approx_kl", "clip_fraction")
        return dict(zip(names, (sums / n_mb).tolist()))

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue training bit-for-bit (nets, Adam, RNGs, rollout state)."""
        return {
            "net": self.net.state_dict(), "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(), "rng": self.rng.bit_generator.state,
            "obs": self._obs, "state": self._state, "prev_action": self._prev_action,
            "prev_reward": self._prev_reward, "starts": self._starts,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`."""
        self.net.load_state_dict(state["net"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        self.rng.bit_generator.state = state["rng"]
        self._obs, self._state = state["obs"], state["state"]
        self._prev_action, self._prev_reward, self._starts = state["prev_action"], state["prev_reward"], state["starts"]

    def policy(self, *, greedy: bool = False, seed: int = 0) -> PPOPolicy:
        """A frozen copy of the current policy for evaluation (``act(obs, env)``)."""
        return PPOPolicy(self.net, greedy=greedy, seed=seed, reward_scale=self.config.reward_scale)


class PPOPolicy:
    """Acts with a trained :class:`ActorCritic`; carries its LSTM state across calls.

    Evaluation loop: ``reset(n)`` once, then per step ``a = act(obs, env)``,
    ``obs, r, term, trunc, info = env.step(a)``, ``observe(r, term, trunc)`` (the LSTM input
    needs r_{t-1}, and its state is reset where an episode ended).
    """

    def __init__(self, net: ActorCritic, *, greedy: bool = False, seed: int = 0, reward_scale: float = 1.0):
        self.net = copy.deepcopy(net).eval()
        self.greedy, self.reward_scale = greedy, reward_scale
        self.generator = torch.Generator().manual_seed(seed)
        self._n = 0

    def reset(self, num_envs: int) -> None:
        """Start fresh episodes in all ``num_envs`` envs."""
        self._n = num_envs
        self._state = self.net.initial_state(num_envs)
        self._prev_action = torch.full((num_envs,), -1, dtype=torch.int64)
        self._prev_reward = torch.zeros(num_envs)

    def act(self, obs: dict[str, np.ndarray], env: Any = None) -> np.ndarray:
        """Actions for all envs: sampled from, or the mode of, softmax over the valid actions."""
        n = obs["action_mask"].shape[0]
        if n != self._n:
            self.reset(n)
        with torch.no_grad():
            logits, _, self._state = self.net.step(to_tensors(obs), self._prev_action, self._prev_reward,
                                                   self._state)
            action = logits.argmax(-1) if self.greedy else sample_actions(logits, self.generator)
        self._last_action = action
        return action.numpy()

    def observe(self, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray) -> None:
        """Feed back the step's reward; zero the state where episodes ended."""
        keep = torch.from_numpy(~np.logical_or(terminated, truncated))
        self._state = tuple(s * keep.view(1, -1, 1) for s in self._state)
        self._prev_action = torch.where(keep, self._last_action, -1)
        r = torch.as_tensor(reward, dtype=torch.float32) * self.reward_scale  # as in training
        self._prev_reward = torch.where(keep, r, 0.0)
