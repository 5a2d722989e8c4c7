"""The puck world: workspace geometry, world state and rules, tasks, MuJoCo scene, height maps.

Importing this package is cheap (no MuJoCo import). It picks MuJoCo's headless EGL renderer
unless ``MUJOCO_GL`` is set already, which must happen before anything imports ``mujoco``.
The gymnasium envs live one layer up, in :mod:`envs`.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
