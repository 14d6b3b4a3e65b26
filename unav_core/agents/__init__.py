"""Learners and planners: PPO (LSTM / MLP), discrete SAC, A* / replanning A* / oracle.

Every policy offers ``reset(num_envs)``, ``act(obs, env) -> (N,) int`` and
``observe(reward, terminated, truncated)``; learners are trained by :func:`unav_core.agents.train.train`.
"""

from .astar import AStarPlanner, GraphSearch, NoPathError, OraclePlanner, ReplanningAStar
from .nets import NetConfig, NonFiniteError
from .policy import PPOPolicy
from .ppo import PPO, PPOConfig, make_ppo
from .sac import SAC, SACConfig, SACPolicy

__all__ = ["PPO", "SAC", "AStarPlanner", "GraphSearch", "NetConfig", "NoPathError", "NonFiniteError",
           "OraclePlanner", "PPOConfig", "PPOPolicy", "ReplanningAStar", "SACConfig", "SACPolicy", "make_ppo"]
