"""Registers the gymnasium ids of the puck world (and the blocks world when available)."""

from __future__ import annotations

import gymnasium as gym

PUCK_IDS = {
    "pucks/Stack-v0": {"task": "stack"},
    "pucks/TwoStacks-v0": {"task": "two_stacks"},
    "pucks/Component-v0": {"task": "component"},
    "pucks/Stairs-v0": {"task": "stairs"},
    "pucks/GridStack-v0": {"task": "stack", "grid_size": 4, "num_pucks": 2},
    "pucks/GridTwoStacks-v0": {"task": "two_stacks", "grid_size": 4, "num_pucks": 4},
}


def register_envs() -> None:
    """Register every id once (safe to call repeatedly)."""
    for env_id, kwargs in PUCK_IDS.items():
        if env_id not in gym.registry:
            gym.register(env_id, entry_point="sim.envs:PuckWorldEnv", kwargs=kwargs, max_episode_steps=None)
    try:
        from abstraction.blocks_world import register_blocks_envs
    except ImportError:  # the abstraction package is optional for the puck world alone
        return
    register_blocks_envs()
