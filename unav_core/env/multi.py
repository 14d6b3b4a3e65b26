"""Several worlds stepped as one batched env: a model trained on many cities at once.

:class:`MultiWorldVectorEnv` concatenates :class:`~unav_core.env.NavVectorEnv` s built on
different worlds (e.g. every available city but a held-out one: the paper's leave-one-city-out
generalization). The observation and action spaces are the same in every city (``K`` out-road
slots), so a learner sees one env of ``Σ N_i`` vehicles; each part keeps its own world, task
sampler (its own curriculum) and RNG. ``info["episode"]`` gains a ``world`` column (the part's
index) because task indices refer to the part's own task set.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cached_property
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .gym_api import NavVectorEnv


class MultiWorldVectorEnv(VectorEnv):
    """The parts' vehicles side by side, in the order of ``envs``.

    Parameters
    ----------
    envs
        Batched envs on different worlds, with equal ``K`` (max out-road slots).

    Raises
    ------
    ValueError
        If fewer than one part is given or the parts' spaces differ.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, envs: Sequence[NavVectorEnv]) -> None:
        self.envs = list(envs)
        if not self.envs:
            raise ValueError("MultiWorldVectorEnv needs at least one env")
        first = self.envs[0]
        for env in self.envs[1:]:
            if env.single_action_space != first.single_action_space:
                raise ValueError(f"MultiWorldVectorEnv: {env.graph.city!r} has action space "
                                 f"{env.single_action_space}, {first.graph.city!r} has {first.single_action_space} "
                                 "(build every part with the same EnvConfig.max_actions_roads)")
        self.sizes = [env.num_envs for env in self.envs]
        self.bounds = np.cumsum([0, *self.sizes])
        self.num_envs = int(self.bounds[-1])
        self.single_observation_space = first.single_observation_space
        self.single_action_space = first.single_action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.cities = tuple(env.graph.city for env in self.envs)

    def set_progress(self, frac: float) -> None:
        """Training progress for every part's sparse-to-dense shaping schedule."""
        for env in self.envs:
            env.set_progress(frac)

    def action_masks(self) -> np.ndarray:
        """``(Σ N_i, K+1)`` bool: the actions each vehicle allows now."""
        return np.concatenate([env.action_masks() for env in self.envs])

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict | None = None):
        """Reset every part. With one ``seed`` part ``i`` is seeded from ``(seed, i)``, so parts
        differ and runs repeat; with one seed per part (gymnasium's list form), part ``i`` is reset
        with ``seed[i]`` exactly as it would be alone (a population's members, see
        :mod:`unav_core.agents.population`).

        Raises
        ------
        ValueError
            If a seed list does not have one seed per part.
        """
        if isinstance(seed, Sequence):
            if len(seed) != len(self.envs):
                raise ValueError(f"reset got {len(seed)} seeds for {len(self.envs)} parts")
            seeds = [int(s) for s in seed]
        elif seed is not None:
            seeds = [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(len(self.envs))]
        else:
            seeds = [None] * len(self.envs)
        results = [env.reset(seed=s, options=options) for env, s in zip(self.envs, seeds)]
        return _cat([r[0] for r in results]), {"action_mask": self.action_masks()}

    def step(self, actions):
        return self.step_rows(actions, None)

    def step_rows(self, actions, active: np.ndarray | None):
        """:meth:`step` of the parts whose vehicles are ``active`` (bool ``(Σ N_i,)``, one value per part;
        ``None``: all). The others are not stepped at all (vehicles, traffic clock, sampler and RNG stay
        as they are): their rows come back with zero observations and rewards, no episode ending.

        Raises
        ------
        ValueError
            If ``actions`` has the wrong shape, or ``active`` differs within a part.
        """
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape ({self.num_envs},), got {actions.shape}")
        spans = list(zip(self.bounds[:-1], self.bounds[1:]))
        if active is None:
            stepping = [True] * len(self.envs)
        else:
            stepping = [bool(active[a]) for a, _ in spans]
            if any(bool(active[a:b].any()) != bool(active[a:b].all()) for a, b in spans):
                raise ValueError("step_rows: a part's vehicles step together; give one active value per part")
        parts = [env.step(actions[a:b]) if on else self._waiting(env)
                 for env, (a, b), on in zip(self.envs, spans, stepping)]
        obs = _cat([p[0] for p in parts])
        reward, terminated, truncated = (np.concatenate([p[k] for p in parts]) for k in (1, 2, 3))
        info: dict[str, Any] = {"action_mask": np.concatenate([p[4]["action_mask"] for p in parts])}
        if any("episode" in p[4] for p in parts):
            info["episode"] = _cat([self._episode(i, p[4]) for i, p in enumerate(parts)])
            info["final_obs"] = _cat([p[4]["final_obs"] if "final_obs" in p[4] else _zeros_like(p[0])
                                      for p in parts])
            info["_final_obs"] = terminated | truncated
        return obs, reward, terminated, truncated, info

    def _waiting(self, env: NavVectorEnv) -> tuple:
        """What a part that is not stepped contributes to :meth:`step_rows`."""
        n, no = env.num_envs, np.zeros(env.num_envs, dtype=bool)
        obs = {k: np.zeros((n, *space.shape), dtype=space.dtype)
               for k, space in self.single_observation_space.spaces.items()}
        return obs, np.zeros(n), no, no, {"action_mask": env.action_masks()}

    def _episode(self, i: int, info: dict[str, Any]) -> dict[str, np.ndarray]:
        n = self.sizes[i]
        ep = info.get("episode")
        if ep is None:  # no episode ended in this part: every row invalid ("done" False)
            ep = {k: np.zeros(n, dtype=dtype) for k, dtype in self._episode_dtypes.items()}
        return {**ep, "world": np.full(n, i, dtype=np.int64)}

    @cached_property
    def _episode_dtypes(self) -> dict[str, np.dtype]:
        """The fields of ``info["episode"]`` and their dtypes (read once off an all-invalid record)."""
        core = self.envs[0]._core
        none = np.zeros(core.num_envs, bool)
        return {k: v.dtype for k, v in core.episode_stats(none, {"success": none, "collision": none}, none).items()}

    @property
    def sampler(self):
        """The first part's task sampler (its curriculum level is what the training log records)."""
        return self.envs[0].sampler

    def state_dict(self) -> dict[str, Any]:
        """Every part's mutable state (for checkpoints)."""
        return {"parts": [env.state_dict() for env in self.envs]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned.

        Raises
        ------
        ValueError
            If the checkpoint holds another number of parts.
        """
        if len(state["parts"]) != len(self.envs):
            raise ValueError(f"checkpoint has {len(state['parts'])} worlds, this env has {len(self.envs)}")
        for env, part in zip(self.envs, state["parts"]):
            env.load_state_dict(part)


def _cat(dicts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.concatenate([d[k] for d in dicts]) for k in dicts[0]}


def _zeros_like(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: np.zeros_like(v) for k, v in obs.items()}
