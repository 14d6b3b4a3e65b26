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

Two update schedules (``PPOConfig.schedule``)
---------------------------------------------
``"rollout"`` (default; CleanRL's): the N envs step T times (``rollout_steps``), then one update
on those N × T transitions. Truncated BPTT: each env's T steps are cut into sequences of
``bptt_steps`` steps (``bptt_steps = 0``: one sequence of T steps), each replayed from the LSTM
state stored at its first step during the rollout — an episode cut by the rollout boundary
continues from the state it had there. Minibatches hold ``batch_size`` whole sequences, replayed
time-major in one :func:`~unav_core.agents.nets.masked_lstm` call (state zeroed at episode starts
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
from .policy import PPOPolicy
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

SCHEDULES = ("rollout", "episode")
"""Values of :attr:`PPOConfig.schedule`."""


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
    schedule
        ``"rollout"`` (default): one update per rollout of N envs × ``rollout_steps`` steps
        (CleanRL). ``"episode"``: Algorithm 1's schedule, one update per finished episode on its
        transitions (module docstring: the vectorised form and why it keeps Algorithm 1's ratio
        of updates and gradient steps to episodes).
    batch_size
        Rollout schedule: the paper's "batch size 64" read as **sequences per minibatch** — a
        sequence is ``bptt_steps`` consecutive steps of one env, so a minibatch holds
        ``64 × bptt_steps`` transitions; a rollout of N envs has ``N × rollout_steps / bptt_steps``
        sequences.
    episode_minibatch
        Episode schedule: transitions per minibatch, 64 (the paper's "batch size 64" read as
        transitions).
    rollout_steps
        T, steps per env per rollout: 32 (CleanRL uses 128 with 8 envs; with 64 envs 32 keeps
        a rollout at about 2,000 transitions and episodes last about 10–60 steps).
    bptt_steps
        L, the truncated-BPTT length: 8. Each sequence is replayed from the LSTM state
        stored at its first step during the rollout (zeros after an episode start), with
        the state reset at episode starts inside it. With 64 envs this gives 4 minibatches
        per epoch, 16 gradient steps per rollout — CleanRL's ``ppo_atari_lstm`` ratio of
        gradient steps to transitions (16 per 1,024) within a factor of two. ``0``: whole-episode
        memory — under the episode schedule an episode is one sequence from its zero state; under
        the rollout schedule a sequence is an env's whole rollout (L = T, reset where episodes
        start; an episode cut by the rollout boundary starts from its stored state there), and a
        minibatch of ``batch_size`` sequences holds ``batch_size × T`` transitions.
    gae_lambda
        λ of GAE (Eq. 22): 0.95 (PPO paper; CleanRL).
    clip_coef
        ε of Eq. 23: 0.2 (PPO paper; CleanRL ``ppo.py``).
    update_epochs
        Passes over each rollout (or episode): 4 (CleanRL).
    ent_coef
        C₂ of Eq. 26: 0.01 (PPO paper Atari; CleanRL).
    vf_coef
        C₁ of Eq. 26: 0.5 (CleanRL) on the plain squared error of Eq. 24.
    max_grad_norm
        Global gradient-norm clip: 0.5 (CleanRL).
    norm_adv
        Normalise advantages per minibatch (CleanRL); per episode under the episode schedule.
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
    schedule: str = "rollout"
    batch_size: int = 64
    episode_minibatch: int = 64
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
        check_fields(self, positive=("learning_rate", "batch_size", "episode_minibatch", "rollout_steps",
                                     "update_epochs", "max_grad_norm", "reward_scale"),
                     unit=("gamma", "gae_lambda"), at_least={"bptt_steps": 0},
                     choices={"schedule": SCHEDULES})
        if self.bptt_steps and self.rollout_steps % self.bptt_steps:
            raise ValueError(f"PPOConfig.rollout_steps ({self.rollout_steps}) must be a multiple of "
                             f"bptt_steps ({self.bptt_steps}) (or set bptt_steps=0 for whole-episode memory)")

    @property
    def sequence_steps(self) -> int:
        """L of the rollout schedule's sequences: ``bptt_steps``, or T for whole-episode memory."""
        return self.bptt_steps or self.rollout_steps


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

    Attributes
    ----------
    collected_steps
        Vector steps of the last :meth:`collect` (under the episode schedule: until an episode ended).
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

    # ------------------------------------------------------------------ acting
    def start(self, obs: dict[str, np.ndarray]) -> None:
        """Begin from the env's reset observation: zero state, no previous action (all episodes start)."""
        self._obs = obs
        self._state = self.net.initial_state(self.num_envs)
        self._prev_action = torch.full((self.num_envs,), -1, dtype=torch.int64)
        self._prev_reward = torch.zeros(self.num_envs)
        self._starts = np.ones(self.num_envs, dtype=bool)

    def _act_step(self, env: gym.vector.VectorEnv) -> tuple[dict[str, Any], dict[str, Any]]:
        """One vector step: act, step the env, carry the state on; returns the transition and the env's info.

        The transition holds the step's inputs (``obs``, ``prev_action``, ``prev_reward``,
        ``starts``, the LSTM ``state`` entering it) and outcome (``action``, ``logp``, ``value``,
        scaled ``reward``, ``done``).
        """
        obs = to_tensors(self._obs)
        step = {"obs": obs, "prev_action": self._prev_action, "prev_reward": self._prev_reward,
                "starts": self._starts, "state": self._state}
        with torch.no_grad():
            logits, value, state = self.net.step(obs, self._prev_action, self._prev_reward, self._state)
            action = sample_actions(logits, self.generator)
            logp = torch.log_softmax(logits, -1).gather(-1, action.unsqueeze(-1)).squeeze(-1)
        next_obs, reward, terminated, truncated, info = env.step(action.numpy())
        check_finite_reward(reward)
        reward_t = torch.as_tensor(reward, dtype=torch.float32) * self.config.reward_scale
        done = np.logical_or(terminated, truncated)  # the step limit is terminal (time_frac is observed)
        keep = torch.from_numpy(~done)
        self._state = tuple(s * keep.view(1, -1, 1) for s in state)  # reset h, c at episode starts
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
            if t % L == 0:  # stored state each replayed sequence starts from (truncated BPTT)
                for stored, s in zip(self.buf_h, self._state):
                    stored[t // L] = s[0]
            step, info = self._act_step(env)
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
            _, self._next_value, _ = self.net.step(to_tensors(self._obs), self._prev_action, self._prev_reward,
                                                   self._state)
        self.collected_steps = cfg.rollout_steps
        return finished

    def _collect_episodes(self, env: gym.vector.VectorEnv) -> list[dict[str, np.ndarray]]:
        """Episode schedule: step until at least one episode has ended; keep every env's transitions."""
        finished, self.collected_steps = [], 0
        while not self._finished:
            step, info = self._act_step(env)
            self.collected_steps += 1
            self.store.add(pack(transition_columns(step), 1)[0], step["state"])
            if step["done"].any():
                self._finished += self.store.pop(step["done"])
                finished.append(info["episode"])
        return finished

    # ------------------------------------------------------------------ update
    def update(self) -> dict[str, float]:
        """PPO update(s) on what the last :meth:`collect` gathered; returns mean loss terms and
        ``updates``, the number of PPO updates made (1 per rollout, or 1 per finished episode).

        Raises
        ------
        NonFiniteError
            If a loss or the gradient norm is NaN/inf (that minibatch's step is not applied).
        """
        if self.config.schedule == "episode":
            sums, n_mb, n_updates = torch.zeros(6), 0, len(self._finished)
            for episode in self._finished:  # in the order they ended: env order within a vector step
                s, n = self._update_episode(episode)
                sums, n_mb = sums + s, n_mb + n
            self._finished = []
        else:
            (sums, n_mb), n_updates = self._update_rollout(), 1
        names = ("total", "policy", "value", "entropy", "approx_kl", "clip_fraction")
        return dict(zip(names, (sums / max(n_mb, 1)).tolist())) | {"updates": float(n_updates)}

    def _update_rollout(self) -> tuple[torch.Tensor, int]:
        """The rollout schedule's update on the last rollout; returns summed loss terms and minibatches."""
        cfg = self.config
        T, N = cfg.rollout_steps, self.num_envs
        advantages, returns = gae(self.buf_rewards, self.buf_values, self.buf_dones, self._next_value,
                                  gamma=cfg.gamma, lam=cfg.gae_lambda)
        # Cut every env's T steps into C = T / L sequences of L = sequence_steps; sequence q = c·N + n
        # holds steps c·L .. c·L+L−1 of env n and starts from the LSTM state stored there.
        L = cfg.sequence_steps
        C, S = T // L, (T // L) * N
        keep = torch.from_numpy(~self.buf_starts).float()
        keep.view(C, L, N)[:, 0] = 1.0  # a sequence's first step continues its stored state
        columns = {**self.buf_obs, "prev_action": self.buf_prev_action, "prev_reward": self.buf_prev_reward,
                   "action": self.buf_actions, "logp": self.buf_logp, "adv": advantages, "ret": returns,
                   "keep": keep}
        # One float matrix, row q·L + l = step l of sequence q, so a minibatch is one gather.
        data, layout = pack(columns, 2)
        data = data.view(C, L, N, -1).transpose(1, 2).reshape(S * L, -1)
        h0 = tuple(s.reshape(S, -1) for s in self.buf_h)
        sums, n_mb = torch.zeros(6), 0
        for _ in range(cfg.update_epochs):
            order = self.rng.permutation(S)
            for lo in range(0, S, cfg.batch_size):
                seqs = torch.from_numpy(np.sort(order[lo:lo + cfg.batch_size]))
                B = seqs.numel()
                col = unpack(data[(seqs * L + torch.arange(L).unsqueeze(1)).view(-1)], layout, self.shapes)
                logits, values = self.net.replay(observation(col), col["prev_action"].long(), col["prev_reward"],
                                                 col["keep"].view(L, B), (h0[0][seqs], h0[1][seqs]))
                adv = col["adv"]
                if cfg.norm_adv:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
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
        rcol = unpack(replay.rows, self._layout, self.shapes)
        sums, n_mb = torch.zeros(6), 0
        for _ in range(cfg.update_epochs):
            order = self.rng.permutation(T)
            for lo in range(0, T, cfg.episode_minibatch):
                steps = torch.from_numpy(np.sort(order[lo:lo + cfg.episode_minibatch]))
                # the whole episode replayed (the memory's gradient spans it), the loss on the minibatch's steps
                logits, values = self.net.replay(observation(rcol), rcol["prev_action"].long(), rcol["prev_reward"],
                                                 None, replay.h0)
                rows = replay.position[steps]
                mb_targets = {k: v[steps] for k, v in targets.items()}
                sums += self._gradient_step(logits[rows], values[rows], mb_targets, advantages[steps])
                n_mb += 1
        return sums, n_mb

    def _gradient_step(self, logits: torch.Tensor, values: torch.Tensor, col: dict[str, torch.Tensor],
                       adv: torch.Tensor) -> torch.Tensor:
        """One clipped-PPO gradient step (Eq. 20, 23–26) on a minibatch; returns its loss terms."""
        cfg = self.config
        new_logp = torch.log_softmax(logits, -1).gather(-1, col["action"].long().unsqueeze(-1)).squeeze(-1)
        loss = ppo_loss(new_logp, col["logp"], adv, values, col["ret"], masked_entropy(logits),
                        clip_coef=cfg.clip_coef, vf_coef=cfg.vf_coef, ent_coef=cfg.ent_coef)
        optimizer_step(loss.total, self.optimizer, max_grad_norm=cfg.max_grad_norm, what="PPO loss")
        return torch.stack([loss.total, loss.policy, loss.value, loss.entropy, loss.approx_kl,
                            loss.clip_fraction]).detach()

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue training bit-for-bit (nets, Adam, RNGs, acting state, episodes in flight)."""
        state = {
            "net": self.net.state_dict(), "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(), "rng": self.rng.bit_generator.state,
            "obs": self._obs, "state": self._state, "prev_action": self._prev_action,
            "prev_reward": self._prev_reward, "starts": self._starts,
        }
        if self.config.schedule == "episode":
            state["store"] = self.store.state_dict()
            state["finished"] = [(e.rows, e.states) for e in self._finished]
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`."""
        self.net.load_state_dict(state["net"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        self.rng.bit_generator.state = state["rng"]
        self._obs, self._state = state["obs"], state["state"]
        self._prev_action, self._prev_reward, self._starts = state["prev_action"], state["prev_reward"], state["starts"]
        if self.config.schedule == "episode":
            self.store.load_state_dict(state["store"])
            self._finished = [Episode(rows, states) for rows, states in state["finished"]]

    def policy(self, *, greedy: bool = False, seed: int = 0) -> PPOPolicy:
        """A frozen copy of the current policy for evaluation (``act(obs, env)``)."""
        return PPOPolicy(self.net, greedy=greedy, seed=seed, reward_scale=self.config.reward_scale)
