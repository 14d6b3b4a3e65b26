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
    (the Observation Space section of :class:`NavEnv`)."""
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
    """``N`` navigation envs of :class:`NavEnv`'s MDP (its docstring is the spec), stepped together with
    numpy (SAME_STEP autoreset: a finished env's observation is already its next episode's first).

    Parameters
    ----------
    num_envs
        Number of vehicles.
    world, sampler, config, reward
        As for :class:`NavEnv` (``gymnasium.make_vec("IraqiUNav-v0", city=...)`` builds the world).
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
    """One navigation env: the goal-conditioned MDP of paper Eq. 2–6 on a real road graph (the
    gymnasium single-env API; :class:`NavVectorEnv` steps ``N`` of them together with numpy).

    ## Description
    One step drives one road from the current node to its end node (or waits one traffic interval
    at the node), through recorded SUMO traffic, dynamic obstacles and road closures, towards the
    task's goal node. Registered as ``"IraqiUNav-v0"`` by :mod:`unav_core.world_building`, which builds a
    city's world for ``gymnasium.make("IraqiUNav-v0", city=...)``.

    ## Action Space
    ``Discrete(K+1)``: ``a < K`` drives the out-road in slot ``a``; ``a = K`` waits
    ``interval_s`` at the node. Masked out: empty slots and roads *sensed* closed. A masked
    action raises ``ValueError``.

    ## Observation Space
    A ``gymnasium.spaces.Dict`` of float32 boxes (:func:`observation_space`), ``K = EnvConfig.max_actions_roads``:

    ``"roads"`` ``(K, F_road)``: one row per slot of the current node's out-roads, sorted by
    heading (slot ``j`` = ``graph.out_edges[node, j]``); rows past the node's out-degree are 0.
    Columns (:data:`ROAD_FEATURES`):

     0 ``rel_cos``, 1 ``rel_sin``  cos/sin of (road heading − bearing from node to goal)
     2 ``length``        road length / ``length_scale_m`` (clipped at ``obs_clip``)
     3 ``highway``, 4 ``major``, 5 ``minor``   road-class one-hot
     6 ``congestion``    recorded SUMO speed / free-flow speed now, in [0, 1] (1 = free)
     7 ``obstacle_seen`` an obstacle on the road is sensed now (sensor may miss it)
     8 ``closure_seen``  the road is sensed closed now (or the vehicle was turned back from it)
     9 ``next_degree``   street count of the road's end node / K
    10 ``u_turn``        the road leads back to the node the vehicle just came from
    11 ``valid``         1 for a real road in this slot
    12 ``end_goal_dist`` straight-line distance from the road's end node to the goal / ``dist_scale_m``

    ``"ego"`` ``(F_ego,)`` (:data:`EGO_FEATURES`): 0 ``speed`` (mean speed on the last road /
    ``speed_scale_mps``; 0 after a wait, a turn-back or at the start), 1 ``heading_cos``,
    2 ``heading_sin`` (heading of the last road; 0, 0 at the start), 3 ``time_frac`` (steps /
    step limit), 4 ``last_wait`` (the last action was wait).

    ``"goal"`` ``(F_goal,)`` (:data:`GOAL_FEATURES`): 0 ``dx``, 1 ``dy`` (goal − vehicle in
    metres / ``dist_scale_m``, east/north), 2 ``dist`` (straight-line distance / ``dist_scale_m``).

    The paper's state as switches (``EnvConfig``; off in the engineered defaults, on in the
    as-written Proposed Method, :mod:`unav_core.study.registry.deviations`):

    * ``observe_position``: Eq. 2's ``X_t, Y_t`` — ``"ego"`` gains ``pos_x``, ``pos_y``, the current
      node's coordinates normalised to ``[0, 1]`` within the study area's bounding box.
    * ``local_map="ego_graph"`` (``local_map_hops`` ≥ 2): Algorithm 1 step 5's local map — each
      ``"roads"`` row gains the :data:`~unav_core.env.config.LOCAL_MAP_FEATURES` of the roads 2..hops hops
      beyond that slot's road (:mod:`unav_core.env.local_map`), flattened after the one-hop columns.

    ``"action_mask"`` ``(K+1,)``: 1 where the action is allowed (same as ``info["action_mask"]`` and
    ``env.action_masks()``, the sb3-contrib convention, so ``MaskablePPO`` trains on
    ``gymnasium.make("IraqiUNav-v0", ...)`` without a wrapper).

    There is no visited-node map and no remaining-shortest-path feature: memory is the
    policy's job (paper: LSTM).

    ## Transition
    Travel time of road ``e`` entered at simulated time ``t`` is
    ``edge_length[e] / max(speed[bin(t), e], min_speed_mps)`` from the recorded SUMO series
    (after the recorded horizon the last interval holds).

    * Sensor: the vehicle senses obstacles and closures on its current node's out-roads (and,
      for :meth:`NavVectorEnv.sensed_edge_cost`, on every road whose start lies within
      ``sensor_range_m``); each (road, interval) is missed with probability
      ``sensor_miss_rate`` (a deterministic hash of episode, road and interval, so the same
      miss persists through the interval and the observation and planner view agree).
    * Closed road not sensed (a miss): entering it turns the vehicle back — it stays at the node,
      loses ``closure_turnback_s`` seconds, and the road is then shown closed (and masked) until
      the vehicle leaves the node.
    * Collision: entering a road that holds an obstacle of type ``k`` (sensed or not; avoiding
      means not entering it) ends the episode with probability ``events.collision_prob[k]``.
    * Scenario ``road_closures``: at the steps ``ceil(f × hops)`` for ``f`` in
      ``route_closure_at``, the road that starts ``route_closure_ahead`` roads ahead on the
      vehicle's current shortest route (by length, from where it is then) closes for
      ``route_closure_s`` seconds (it is seen, like any closure, once within sensor range).

    ## Rewards
    ``R = goal_bonus·[goal] − collision_penalty·[collision] − step_cost + R_shaping + R_smooth``.
    ``R_shaping`` with ``d = d_geo(s, g)`` (graph shortest-path metres, precomputed per goal)
    and weight ``w`` from the sparse-to-dense schedule:

    * ``"potential"`` (default): ``w·τ·(d(s) − γ·d(s'))`` with ``d(s') := 0`` at terminal
      states, i.e. ``F = γΦ(s') − Φ(s)`` for ``Φ = −w·τ·d`` (Ng, Harada & Russell 1999). It is
      the default because it provably leaves the optimal policy unchanged, while the paper's
      literal per-step term rewards ending episodes early (a collision far from the goal stops
      a stream of negative rewards).
    * ``"paper"``: the literal Eq. 5, ``−w·τ·d(s')`` every step.

    The env starts at training progress 1 (``w`` = 1, dense); trainers call
    :meth:`NavVectorEnv.set_progress` for the ``"progress"`` schedule.

    ``R_smooth = −turn_weight·(1 − cos Δheading)/2 − uturn_weight·[U-turn] − stop_go_weight·[wait ↔ move]``
    (the turn term is 0 going straight, 1/2 at a right angle; a U-turn is charged only its own
    weight).

    ## Starting State
    :meth:`reset` draws a task from the sampler (origin, goal, scenario): the vehicle stands at the
    origin node, at its task's ``traffic_time_s`` (or a seeded random time, ``EnvConfig.start_time="random"``),
    with one seeded realisation of the events model.

    ## Episode End
    * Termination: success on arriving at the goal node (``ε = 0`` at node level), or a collision
      (above).
    * Truncation: the step limit ``max(min_step_limit, ceil(step_limit_factor × hops))`` with ``hops``
      the roads on the shortest route (never terminated).

    ``info["episode"]`` holds the episode's scalars
    (:data:`~unav_core.env.config.EPISODE_KEYS`) when it ends: call :meth:`reset` after that.

    ## Planners
    Planners (:meth:`NavVectorEnv.planner_state`, ``sensed_edge_cost``, ``true_edge_cost``,
    ``free_flow_cost``) act through the same slots: the action for edge ``e`` leaving node ``u``
    is ``e - graph.indptr[u]``.

    ## Arguments
    world
        The :class:`NavWorld` (built by :func:`unav_core.world_building.load_world`; the
        ``gymnasium.make("IraqiUNav-v0", city=...)`` path builds it for you).
    sampler
        Task sampler (default: uniform over the training split; a curriculum's
        :class:`~unav_core.tasks.curriculum.CurriculumSampler` for training).
    config, reward
        :class:`EnvConfig` (observation, dynamics and the paper's state switches) and
        :class:`RewardConfig` (Eq. 5–6).
    render_mode
        ``"rgb_array"`` to record the route for :meth:`render`.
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
