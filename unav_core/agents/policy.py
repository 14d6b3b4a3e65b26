"""What evaluation needs of anything that drives: learned policies and planners alike."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    """A driving policy over a batched env.

    Evaluation loop: ``reset(n)`` once, then per step ``a = act(obs, env)``,
    ``obs, r, term, trunc, info = env.step(a)``, ``observe(r, term, trunc)``. ``env`` gives
    planners their :class:`~unav_core.env.protocols.PlannerView`; learned policies ignore it.
    """

    def reset(self, num_envs: int) -> None:
        """Start fresh episodes in ``num_envs`` envs."""
        ...

    def act(self, obs: dict[str, np.ndarray], env: Any = None) -> np.ndarray:
        """``(N,)`` int actions, valid under ``obs["action_mask"]``."""
        ...

    def observe(self, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray) -> None:
        """The step's outcome (recurrent policies reset their state where episodes ended)."""
        ...
