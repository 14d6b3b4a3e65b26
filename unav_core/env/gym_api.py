"""The gymnasium faces of the navigation core: :class:`NavVectorEnv` (batched) and :class:`NavEnv`."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..tasks.curriculum import TaskSampler
from .config import GOAL_FEATURES, EnvConfig, RewardConfig
from .core import NavCore
from .render import render_env
from .world import NavWorld


class MaskedDiscrete(spaces.Discrete):
    """``Discrete(K+1)`` whose :meth:`sample` without a mask draws among the actions allowed
    now (so ``action_space.sample()`` is always a legal action, e.g. in ``check_env``)."""

    def __init__(self, n: int, core: NavCore, row: int = 0) -> None:
        super().__init__(n)
        self._core, self._row = core, row

    def sample(self, mask=None, probability=None):
        if mask is None and probability is None:
            mask = self._core.vehicles.action_mask[self._row].astype(np.int8)
        return super().sample(mask=mask, probability=probability)


def observation_space(config: EnvConfig) -> spaces.Dict:
    """The observation space of one env with ``config``'s road slots, local map and ego features
    (see the package docstring)."""
    clip, K = float(config.obs_clip), int(config.max_actions_roads)
    return spaces.Dict({
        "roads": spaces.Box(-clip, clip, (K, config.road_columns), np.float32),
        "ego": spaces.Box(-clip, clip, (len(config.ego_features),), np.float32),
        "goal": spaces.Box(-clip, clip, (len(GOAL_FEATURES),), np.float32),
        "action_mask": spaces.Box(0.0, 1.0, (K + 1,), np.float32),
    })


class _CoreView:
    """What both envs expose beyond gymnasium: the planner view, rendering, training progress."""

    _core: NavCore
    render_mode: str | None
    _trace: list[int]

    def set_progress(self, frac: float) -> None:
        """Training progress in ``[0, 1]`` for the ``"progress"`` shaping schedule."""
        if not 0.0 <= float(frac) <= 1.0:
            raise ValueError(f"set_progress: progress must be in [0, 1], got {frac!r}")
        self._core.progress = float(frac)

    def render(self):
        """``rgb_array`` of env 0: network, its route so far, obstacles, closures and goal."""
        if self.render_mode != "rgb_array":
            gym.logger.warn("render() needs render_mode='rgb_array'")
            return None
        return render_env(self._core, 0, self._trace)

    # Planner view (agents/astar.py). The action for edge e at node u is slot e - graph.indptr[u].
    def planner_state(self) -> dict[str, np.ndarray]:
        """``node``, ``goal`` (node ids) and simulated ``time_s`` of every env, ``(N,)`` each."""
        v = self._core.vehicles
        return {"node": v.node.copy(), "goal": v.goal.copy(), "time_s": v.time_s.copy()}

    def sensed_edge_cost(self, i: int = 0) -> np.ndarray:
        """``(m,)`` travel seconds as env ``i``'s vehicle senses them now: live congestion on
        every edge, inf where it currently sees an obstacle or closure."""
        return self._core.sensed_edge_cost(int(i))

    def true_edge_cost(self, i: int, t_s: float, *, obstacles: bool = False) -> np.ndarray:
        """``(m,)`` true travel seconds at time ``t_s`` in env ``i`` (inf if closed, and with
        ``obstacles`` also where an obstacle stands); oracle only."""
        return self._core.true_edge_cost(int(i), t_s, obstacles=obstacles)

    def free_flow_cost(self) -> np.ndarray:
        """``(m,)`` free-flow travel seconds."""
        return self._core.graph.free_flow_time()

    def events_now(self, i: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Edges holding an obstacle and closed edges (true state) in env ``i`` now (for figures)."""
        return self._core.events_now(int(i))


class NavVectorEnv(_CoreView, VectorEnv):
    """N navigation envs stepped together with numpy (SAME_STEP autoreset).

    Parameters
    ----------
    num_envs
        Number of vehicles.
    world
        The :class:`NavWorld` (built by :func:`unav_core.world_building.load_world`; the
        ``gymnasium.make_vec("IraqiUNav-v0", city=...)`` path builds it for you).
    sampler
        Task sampler (default: uniform over the training split).
    config, reward
        :class:`EnvConfig` and :class:`RewardConfig`.
    render_mode
        ``"rgb_array"`` to record env 0's route for :meth:`render`.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, num_envs: int = 1, *, world: NavWorld, sampler: TaskSampler | None = None,
                 config: EnvConfig | None = None, reward: RewardConfig | None = None,
                 render_mode: str | None = None) -> None:
        self._core = NavCore(world, num_envs, sampler, config or EnvConfig(), reward or RewardConfig())
        self.num_envs = self._core.num_envs
        self.world, self.graph, self.tasks = world, world.graph, world.tasks
        self.single_observation_space = observation_space(self._core.cfg)
        self.single_action_space = spaces.Discrete(self._core.n_slots + 1)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = render_mode
        self._trace: list[int] = []

    @property
    def sampler(self) -> TaskSampler:
        return self._core.sampler

    def action_masks(self) -> np.ndarray:
        """``(N, K+1)`` bool: the actions each env allows now (the sb3-contrib convention; the
        same as ``info["action_mask"]`` and ``obs["action_mask"]``)."""
        return self._core.vehicles.action_mask.copy()

    def state_dict(self) -> dict[str, Any]:
        """The env's mutable state, for checkpoints: the core's vehicle arrays, scalars, RNG and
        task sampler (:meth:`NavCore.state_dict`), and the render trace. The read-only lookup
        tables are rebuilt with the env."""
        return {"core": self._core.state_dict(), "trace": list(self._trace)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned.

        Raises
        ------
        ValueError
            If the state was saved from an env with another number of vehicles.
        """
        self._core.load_state_dict(state["core"])
        self._trace = list(state["trace"])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start new episodes in every env; ``options={"tasks": indices}`` fixes their tasks."""
        super().reset(seed=seed)
        core = self._core
        core.seed(seed if seed is not None else int(self.np_random.integers(2**63)))
        self.action_space.seed(seed)
        tasks = None if not options else options.get("tasks")
        core.start(np.arange(self.num_envs), tasks)
        self._trace = [int(core.vehicles.node[0])]
        obs = core.observe()
        return obs, {"action_mask": core.vehicles.action_mask.copy()}

    def step(self, actions):
        core = self._core
        reward, terminated, truncated, stats = core.step(actions)
        done = terminated | truncated
        info: dict[str, Any] = {}
        if self.render_mode is not None:
            self._trace.append(int(core.vehicles.node[0]))
        if done.any():
            idx = np.flatnonzero(done)
            info["episode"] = core.episode_stats(done, stats, truncated)
            info["final_obs"], info["_final_obs"] = self._final_obs(idx), done
            core.sampler.record(core.vehicles.task[idx], stats["success"][idx])
            core.start(idx)
            if done[0]:
                self._trace = [int(core.vehicles.node[0])]
        obs = core.observe()
        info["action_mask"] = core.vehicles.action_mask.copy()
        return obs, reward, terminated, truncated, info

    def _final_obs(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        """Observations of the finished episodes in ``idx`` as ``(N, ...)`` arrays (zeros elsewhere)."""
        part = self._core.observe(idx)
        full = {k: np.zeros((self.num_envs, *v.shape[1:]), dtype=v.dtype) for k, v in part.items()}
        for k, v in part.items():
            full[k][idx] = v
        return full


class NavEnv(_CoreView, gym.Env):
    """One navigation env (the gymnasium single-env API over the same core).

    Takes the same arguments as :class:`NavVectorEnv` without ``num_envs``. ``info`` holds
    ``action_mask`` every step and ``episode`` (scalars) when the episode ends; call
    :meth:`reset` after that.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, *, world: NavWorld, sampler: TaskSampler | None = None,
                 config: EnvConfig | None = None, reward: RewardConfig | None = None,
                 render_mode: str | None = None) -> None:
        self._core = NavCore(world, 1, sampler, config or EnvConfig(), reward or RewardConfig())
        self.world, self.graph, self.tasks = world, world.graph, world.tasks
        self.observation_space = observation_space(self._core.cfg)
        self.action_space = MaskedDiscrete(self._core.n_slots + 1, self._core)
        self.render_mode = render_mode
        self._done = True
        self._trace: list[int] = []

    def action_masks(self) -> np.ndarray:
        """``(K+1,)`` bool: the actions allowed now (the sb3-contrib convention; the same as
        ``info["action_mask"]`` and ``obs["action_mask"]``)."""
        return self._core.vehicles.action_mask[0].copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start a new episode; ``options={"task": index}`` fixes its task."""
        super().reset(seed=seed)
        core = self._core
        core.seed(seed if seed is not None else int(self.np_random.integers(2**63)))
        tasks = None if not options or options.get("task") is None else np.array([options["task"]])
        core.start(np.zeros(1, dtype=np.int64), tasks)
        self._done = False
        self._trace = [int(core.vehicles.node[0])]
        return _first(core.observe()), {"action_mask": core.vehicles.action_mask[0].copy()}

    def step(self, action):
        if self._done:
            raise RuntimeError("NavEnv.step called after the episode ended: call reset() first")
        core = self._core
        reward, terminated, truncated, stats = core.step(np.array([int(action)]))
        self._trace.append(int(core.vehicles.node[0]))
        obs = _first(core.observe())
        info: dict[str, Any] = {"action_mask": core.vehicles.action_mask[0].copy()}
        done = bool(terminated[0] or truncated[0])
        if done:
            ep = core.episode_stats(np.array([True]), stats, truncated)
            info["episode"] = {k: v[0].item() for k, v in ep.items()}
            core.sampler.record(core.vehicles.task.copy(), stats["success"].copy())
            self._done = True
        return obs, float(reward[0]), bool(terminated[0]), bool(truncated[0]), info


def _first(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: v[0] for k, v in obs.items()}
