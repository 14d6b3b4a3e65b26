"""PPO's hyperparameters (:class:`PPOConfig`): the paper's where it gives them, else CleanRL's / the PPO paper's."""

from __future__ import annotations

from dataclasses import dataclass, field

from ...validation import check_fields
from ..nets import NetConfig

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
        transitions, one vehicle per world; a population's members step episode-synchronously
        (:mod:`unav_core.agents.ppo`), policy lag 0.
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
