"""The goal-conditioned navigation MDP (paper Eq. 2–6) on a real road graph, single and batched.

The env's specification (action and observation spaces, transition, rewards, starting state, episode end,
arguments) is the docstring of :class:`NavEnv`, in Gymnasium's sections. The batched :class:`NavVectorEnv`
advances ``N`` vehicles of the same MDP with numpy array operations (no Python loop over envs); both are
views of one core (:mod:`unav_core.env.core`). :mod:`unav_core.env.sb3` puts the batched env behind SB3's
``VecEnv``; :mod:`unav_core.env.multi` steps several worlds as one batch.
"""

from __future__ import annotations

from .config import EGO_FEATURES, EPISODE_KEYS, GOAL_FEATURES, ROAD_FEATURES, EnvConfig, RewardConfig
from .gym_api import MaskedDiscrete, NavEnv, NavVectorEnv, observation_space
from .world import NavWorld, no_events

__all__ = ["EGO_FEATURES", "EPISODE_KEYS", "GOAL_FEATURES", "ROAD_FEATURES", "EnvConfig", "MaskedDiscrete",
           "NavEnv", "NavVectorEnv", "NavWorld", "RewardConfig", "no_events",
           "observation_space"]

