"""Puck world: workspace geometry, world state and rules, tasks, MuJoCo scene, gymnasium envs.

Importing this package is cheap (no MuJoCo import); the envs are registered on import.
It also picks MuJoCo's headless EGL renderer unless ``MUJOCO_GL`` is set already, which must
happen before anything imports ``mujoco``.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from sim.registration import register_envs

register_envs()
