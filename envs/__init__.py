"""Gymnasium envs of the puck world and the blocks world, and the one task table.

Importing this package registers every id (``pucks/Stack-v0``, ..., ``blocks/Wolfe-v0``) and is
cheap (no MuJoCo import). It also picks MuJoCo's headless EGL renderer unless ``MUJOCO_GL`` is
set already, which must happen before anything imports ``mujoco`` (:mod:`sim` does the same).
"""

import sim  # noqa: F401  (sets MUJOCO_GL before anything imports mujoco)
from envs.registration import register_envs

register_envs()
