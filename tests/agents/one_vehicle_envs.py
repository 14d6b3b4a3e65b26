"""Envs for Algorithm 1's episode schedule in the agents' tests: one vehicle per world."""

from __future__ import annotations

from unav_core.env import NavVectorEnv
from unav_core.env.multi import MultiWorldVectorEnv
from unav_core.tasks.curriculum import CurriculumSampler, UniformSampler


def one_vehicle_worlds(world, n: int = 1, *, curriculum: bool = False) -> NavVectorEnv | MultiWorldVectorEnv:
    """``n`` vehicles on ``world``, one per world (the episode schedule drives each alone): one env of one
    vehicle, or ``n`` of them side by side; each with its own sampler over the training split."""
    idx = world.tasks.indices(split="train")

    def part() -> NavVectorEnv:
        sampler = CurriculumSampler(world.tasks, idx) if curriculum else UniformSampler(idx)
        return NavVectorEnv(1, world=world, sampler=sampler)

    return part() if n == 1 else MultiWorldVectorEnv([part() for _ in range(n)])
