"""The batched :class:`~unav_core.env.NavVectorEnv` behind stable-baselines3's ``VecEnv`` interface.

SB3 steps a ``VecEnv`` of ``N`` envs; :class:`SB3VecEnv` hands it the ``N`` vehicles that
:class:`NavVectorEnv` already advances with numpy, so no per-env Python objects are made.

* sb3-contrib's ``MaskablePPO`` reads :meth:`SB3VecEnv.action_masks` (through
  ``env_method("action_masks")``) and never samples a masked action.
* Learners without masks (SB3 ``PPO``, ``RecurrentPPO``, ...) may pick a masked action; it is
  replaced by wait (action ``K``), which is always allowed.

Usage::

    from sb3_contrib import MaskablePPO
    from unav_core.env.sb3 import SB3VecEnv
    from unav_core.world_building import make_vector_env

    vec = SB3VecEnv(make_vector_env(64, city="erbil", radius_m=800.0, profile="smoke"), seed=0)
    MaskablePPO("MultiInputPolicy", vec, n_steps=32).learn(20_000)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from .gym_api import NavVectorEnv


class SB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` over one :class:`NavVectorEnv` (SAME_STEP autoreset, as SB3 expects).

    Parameters
    ----------
    env
        The batched navigation env; its ``num_envs`` vehicles are SB3's envs.
    seed
        Seed of the first :meth:`reset` when SB3 has not set one with ``seed()``.

    Notes
    -----
    ``get_attr``, ``set_attr`` and ``env_method`` act on the one batched env (every index
    sees the same attribute); ``env_method("action_masks")`` returns one mask row per index.
    """

    def __init__(self, env: NavVectorEnv, seed: int = 0) -> None:
        if not isinstance(env, NavVectorEnv):
            raise TypeError(f"SB3VecEnv wraps a NavVectorEnv, got {type(env).__name__}")
        self.env, self._default_seed = env, int(seed)  # set first: VecEnv.__init__ reads env.render_mode
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._mask = np.ones((env.num_envs, int(env.single_action_space.n)), dtype=bool)
        self._actions = np.zeros(env.num_envs, dtype=np.int64)

    def reset(self) -> VecEnvObs:
        seed = self._seeds[0] if self._seeds[0] is not None else self._default_seed
        obs, info = self.env.reset(seed=seed)
        self._reset_seeds()
        self._mask = info["action_mask"]
        return obs

    def action_masks(self) -> np.ndarray:
        """``(N, K+1)`` bool: the actions each env allows now (the sb3-contrib convention)."""
        return self._mask.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)

    def step_wait(self) -> VecEnvStepReturn:
        a = self._actions
        wait = self._mask.shape[1] - 1
        a = np.where(self._mask[np.arange(self.num_envs), a], a, wait)
        obs, reward, terminated, truncated, info = self.env.step(a)
        self._mask = info["action_mask"]
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(done):
            infos[i]["terminal_observation"] = {k: v[i] for k, v in info["final_obs"].items()}
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            infos[i]["episode"] = {"r": float(info["episode"]["return"][i]), "l": int(info["episode"]["steps"][i])}
            infos[i]["is_success"] = bool(info["episode"]["success"][i])
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.env, attr_name)] * len(self._index_list(indices))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        idx = self._index_list(indices)
        if method_name == "action_masks":
            return list(self.action_masks()[idx])
        return [getattr(self.env, method_name)(*method_args, **method_kwargs)] * len(idx)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(self._index_list(indices))

    def _index_list(self, indices: VecEnvIndices) -> Sequence[int]:
        return list(self._get_indices(indices))
