"""Policy factories the closed loop pickles into its SUMO child processes.

Kept apart from :mod:`unav_core.sumo_eval.compare` so that a child unpickling them imports only
the agents and the env, not the whole study.
"""

from __future__ import annotations

import copy
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from ..agents.ppo import PPO
from ..agents.sac import SAC
from ..agents.train import load_checkpoint, make_learner
from ..env import EnvConfig, observation_space
from ..maps.graph import RoadGraph


class NotTrainedError(LookupError):
    """A trained method has no checkpoint yet."""


class PolicyTemplate:
    """A policy factory that gives every closed-loop episode a fresh copy of one policy.

    Parameters
    ----------
    policy
        A policy (trained or planner); copied once here, so later use of the original (e.g. in
        the graph env) does not change what the closed loop drives.
    """

    def __init__(self, policy: Any) -> None:
        self.policy = copy.deepcopy(policy)

    def __call__(self, graph: RoadGraph) -> Any:
        return copy.deepcopy(self.policy)


class CheckpointPolicy:
    """A policy factory for a trained checkpoint: each call (in the SUMO child process) loads the
    weights with ``weights_only=True`` (:func:`unav_core.agents.train.load_checkpoint`) and returns the
    evaluation policy: greedy over the valid actions, the study's action mode, unless ``greedy=False``
    (actions sampled, as in training).

    Raises
    ------
    NotTrainedError
        If ``checkpoint`` does not exist.
    """

    def __init__(self, checkpoint: Path, learner_config, *, env_config: EnvConfig | None = None, seed: int = 0,
                 greedy: bool = True) -> None:
        self.checkpoint = Path(checkpoint)
        if not self.checkpoint.exists():
            raise NotTrainedError(f"no checkpoint at {self.checkpoint}: train the method first (unav reproduce)")
        self.learner_config, self.seed, self.greedy = learner_config, seed, greedy
        self.env_config = env_config or EnvConfig()  # the run's: its observation space (local map, position)

    def __call__(self, graph: RoadGraph | None = None) -> Any:
        spaces = SimpleNamespace(single_observation_space=observation_space(self.env_config),
                                 num_envs=1)
        learner = make_learner(self.learner_config, spaces, seed=self.seed)
        load_policy_weights(learner, load_checkpoint(self.checkpoint)["learner"])
        return learner.policy(greedy=self.greedy, seed=self.seed)


def load_policy_weights(learner: PPO | SAC, state: dict[str, Any]) -> None:
    """Load into ``learner`` the network its :meth:`policy` acts with (PPO: the actor-critic; SAC: the
    actor) from a training checkpoint's ``learner`` state. The rest of that state (acting state,
    replay, PPO's store of episodes in flight) is sized for the training env's count of envs and is
    not needed to evaluate, so a learner built for one env loads the checkpoint of one built for N."""
    if isinstance(learner, PPO):
        learner.net.load_state_dict(state["net"])
    else:
        learner.actor.load_state_dict(state["actor"])
