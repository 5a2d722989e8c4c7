"""Puck world: workspace geometry, world state and rules, tasks, MuJoCo scene, gymnasium envs.

Importing this package is cheap (no MuJoCo import); the envs are registered on import.
"""

from sim.registration import register_envs

register_envs()
