"""The one table of puck-world tasks: gymnasium ids, their short names and default sizes.

Every spelling of a task resolves here: the env id (``pucks/TwoStacks-v0``), its short name
(``two-stacks``), and the goal kind of :mod:`sim.tasks` (``two_stacks``, with or without a size
such as ``two_stacks2``). :class:`TaskSpec` is how the experiments ask for an env.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

from sim.tasks import TASK_KINDS, Task, TaskError, parse_task


class UnknownTaskError(TaskError):
    """A task name that is neither a registered env id nor a known short name."""


@dataclass(frozen=True)
class TaskEntry:
    """One registered puck-world env.

    Attributes:
        env_id: the gymnasium id.
        alias: the short name the command lines accept.
        kwargs: the env's default keyword arguments (``task`` kind, grid size, pucks).
    """

    env_id: str
    alias: str
    kwargs: dict[str, Any]


TASKS = (
    TaskEntry("pucks/Stack-v0", "stack", {"task": "stack"}),
    TaskEntry("pucks/TwoStacks-v0", "two-stacks", {"task": "two_stacks"}),
    TaskEntry("pucks/Component-v0", "component", {"task": "component"}),
    TaskEntry("pucks/Stairs-v0", "stairs", {"task": "stairs"}),
    TaskEntry("pucks/GridStack-v0", "grid-stack", {"task": "stack", "grid_size": 4, "num_pucks": 2}),
    TaskEntry("pucks/GridTwoStacks-v0", "grid-two-stacks", {"task": "two_stacks", "grid_size": 4, "num_pucks": 4}),
)
"""Every puck-world env id with its short name and defaults."""

PUCK_IDS = {t.env_id: t.kwargs for t in TASKS}
"""Env id -> default keyword arguments."""

TASK_ALIASES = {t.alias: t.env_id for t in TASKS}
"""Short name -> env id."""

DEFAULT_PUCKS = {"stack": 3, "two_stacks": 4, "component": 3, "stairs": 3}
"""Pucks in a scene when a bare goal kind is asked for without ``num_pucks``."""


def env_id_for(name: str) -> str:
    """The env id a task name stands for: an id, a short name, or a goal kind's underscore
    spelling (``two_stacks`` -> ``pucks/TwoStacks-v0``). Raises :class:`UnknownTaskError`."""
    if name in PUCK_IDS:
        return name
    alias = name.replace("_", "-")
    if alias in TASK_ALIASES:
        return TASK_ALIASES[alias]
    known = ", ".join(sorted(TASK_ALIASES) + sorted(PUCK_IDS))
    raise UnknownTaskError(f"unknown task {name!r}; known tasks: {known}")


def resolve_task(task: Task | str, num_pucks: int | None) -> Task:
    """The goal an env is asked for; a bare kind takes its size from ``num_pucks``."""
    if isinstance(task, Task):
        return task
    if task in TASK_KINDS:
        n = DEFAULT_PUCKS[task] if num_pucks is None else num_pucks
        if not isinstance(n, (int, np.integer)) or n < 2:
            raise TaskError(f"num_pucks must be an integer >= 2, got {num_pucks!r}")
        size = {"stack": n, "component": n, "two_stacks": n // 2, "stairs": 3}[task]
        return Task(task, int(size))
    return parse_task(task)


@dataclass(frozen=True)
class TaskSpec:
    """Which env to make: an env id (or short name) plus the overrides of its defaults."""

    env_id: str
    """Registered gymnasium id, e.g. ``pucks/GridStack-v0``, or a short name from TASK_ALIASES."""
    num_pucks: int | None = None
    """Pucks in the scene (None: the id's default)."""
    grid_size: int | None = None
    """C of the C x C grid world (None: the id's default; pixel ids have none)."""
    resolution: int | None = None
    """Height-map side R for pixel tasks (None: the id's default, 112)."""
    max_steps: int = 20
    """Steps before an episode is truncated (thesis: 20)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "env_id", env_id_for(self.env_id))

    @property
    def is_grid(self) -> bool:
        return self.grid_size is not None or "grid_size" in PUCK_IDS[self.env_id]

    def make(self, executor: str = "kinematic", **kwargs: Any) -> gymnasium.Env:
        """The env (``executor`` "kinematic" or "arm")."""
        import envs  # noqa: F401  (registers the ids)

        opts: dict[str, Any] = {"executor": executor, "max_steps": self.max_steps, **kwargs}
        if self.num_pucks is not None:
            opts["num_pucks"] = self.num_pucks
        if self.grid_size is not None:
            opts["grid_size"] = self.grid_size
        if self.resolution is not None and not self.is_grid:
            opts["resolution"] = self.resolution
        return gymnasium.make(self.env_id, **opts)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
