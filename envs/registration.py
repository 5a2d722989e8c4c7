"""Registers the gymnasium ids of the puck world and the blocks world."""

from __future__ import annotations

import gymnasium as gym

from envs.blocks_world import ENV_ID as BLOCKS_ENV_ID
from envs.task_table import TASKS


def register_envs() -> None:
    """Register every id once (safe to call repeatedly)."""
    for entry in TASKS:
        if entry.env_id not in gym.registry:
            gym.register(entry.env_id, entry_point="envs.pucks:PuckWorldEnv", kwargs=entry.kwargs,
                         max_episode_steps=None)
    if BLOCKS_ENV_ID not in gym.registry:
        gym.register(id=BLOCKS_ENV_ID, entry_point="envs.blocks_world:BlocksWorldEnv")
