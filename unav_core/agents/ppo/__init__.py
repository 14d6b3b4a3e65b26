"""PPO for the navigation env: Curriculum LSTM-PPO, PPO-LSTM, PPO (MLP) and the ablations.

One learner with switches, not copies (paper Table 3 and Table 8; the methods' full settings,
the as-written switches included, are in :mod:`unav_core.study.registry.methods`):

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

Modules, in the order a reader follows the algorithm (CleanRL's ``ppo_atari_lstm.py`` split by job):
:mod:`.config` (the hyperparameters), :mod:`.learner` (the shared part: networks, acting, one
clipped-PPO gradient step, checkpoints, members), :mod:`.rollout` and :mod:`.episode` (the two
schedules: each a ``collect`` and an ``update`` of about 15 lines, GAE → epochs → minibatches → loss →
optimiser step), :mod:`.storage` (what a schedule keeps between collecting and learning) and
:mod:`.loss` (GAE, Eq. 21–22, and the clipped loss, Eq. 20, 23–26). :func:`make_ppo` builds the
learner a :class:`PPOConfig` asks for.

Acting: the N envs step together; the LSTM state is carried between steps and zeroed where an
episode ends (Algorithm 1, line 9). The step limit is terminal for the learner (no bootstrap from
the final observation): the observation carries ``time_frac`` (time-aware PPO, Pardo et al. 2018);
bootstrapping there would tell the critic that waiting out the clock leads on to more value.

Population
----------
``make_ppo(..., seed=(s_0, …, s_{S−1}))`` trains S independent members at once (either schedule;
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
(:mod:`unav_core.agents.ppo.storage`).
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym

from .config import SCHEDULES, PPOConfig
from .episode import EpisodePPO, check_one_vehicle_per_world
from .learner import PPO
from .loss import episode_gae, gae, ppo_loss
from .rollout import RolloutPPO

__all__ = ["PPO", "SCHEDULES", "EpisodePPO", "PPOConfig", "RolloutPPO", "check_one_vehicle_per_world",
           "episode_gae", "gae", "make_ppo", "ppo_loss"]

LEARNERS: dict[str, type[PPO]] = {"rollout": RolloutPPO, "episode": EpisodePPO}
"""The learner class of each :attr:`PPOConfig.schedule`."""


def make_ppo(observation_space: gym.spaces.Dict, num_envs: int, *, config: PPOConfig | None = None,
             seed: int | Sequence[int] = 0) -> PPO:
    """The PPO learner of ``config.schedule`` (:class:`RolloutPPO` or :class:`EpisodePPO`); arguments as
    :class:`~unav_core.agents.ppo.learner.PPO`'s."""
    config = config if config is not None else PPOConfig()
    return LEARNERS[config.schedule](observation_space, num_envs, config=config, seed=seed)
