"""Goal predicates of the puck-world tasks and the start-state sampler."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.errors import PucksError
from sim.state import NOT_HELD, WorldState
from sim.workspace import Workspace

COMPONENT_GAP = 0.032
"""Two table pucks are neighbours when their rims are at most this far apart [m]: the original's
``tolerance = 8`` px at 4 mm a pixel (``abstract/envs/continuous_component.py``,
``continuous_stairs.py`` in ondrejbiza/aamas_19), in metres so it holds at every resolution."""


class TaskError(PucksError, ValueError):
    """An unknown task or a task parameter that cannot work."""


def _stack_heights(state: WorldState) -> list[int]:
    return [len(s) for s in state.stacks()]


def _neighbours(state: WorldState, a: int, b: int, gap: float) -> bool:
    dist = float(np.hypot(*(state.positions[a] - state.positions[b])))
    return dist <= state.radii[a] + state.radii[b] + gap


def is_stack(state: WorldState, n: int) -> bool:
    """Some stack has at least ``n`` pucks."""
    return max(_stack_heights(state), default=0) >= n


def is_two_stacks(state: WorldState, n: int) -> bool:
    """Two separate stacks of at least ``n`` pucks each."""
    return sum(h >= n for h in _stack_heights(state)) >= 2


def is_component(state: WorldState, n: int, gap: float = COMPONENT_GAP) -> bool:
    """At least ``n`` table pucks, none stacked, form one connected neighbour graph."""
    if state.held != NOT_HELD or np.any(state.levels != 0):
        return False
    table = list(range(state.num_pucks))
    if len(table) < n:
        return False
    # Grow one component from each puck; goal if any reaches n pucks.
    for start in table:
        seen, frontier = {start}, [start]
        while frontier:
            a = frontier.pop()
            for b in table:
                if b not in seen and _neighbours(state, a, b, gap):
                    seen.add(b)
                    frontier.append(b)
        if len(seen) >= n:
            return True
    return False


def is_stairs(state: WorldState, gap: float = COMPONENT_GAP) -> bool:
    """A stack of exactly two and a table puck next to its base (three pucks)."""
    stacks = state.stacks()
    for s in stacks:
        if len(s) != 2:
            continue
        for other in stacks:
            if len(other) == 1 and _neighbours(state, s[0], other[0], gap):
                return True
    return False


@dataclass(frozen=True)
class Task:
    """A goal predicate with the puck count it needs.

    Attributes:
        kind: one of ``stack``, ``two_stacks``, ``component``, ``stairs``.
        size: n of stack(n), two_stacks(n), component(n); 3 for stairs.
    """

    kind: str
    size: int

    def __post_init__(self) -> None:
        if self.kind not in TASK_KINDS:
            raise TaskError(f"unknown task kind {self.kind!r}; known: {sorted(TASK_KINDS)}")
        if self.kind == "stairs" and self.size != 3:
            raise TaskError(f"stairs is defined for 3 pucks, got size {self.size}")
        if self.size < 2:
            raise TaskError(f"task size must be at least 2, got {self.size}")

    @property
    def min_pucks(self) -> int:
        return 2 * self.size if self.kind == "two_stacks" else self.size

    @property
    def name(self) -> str:
        return f"{self.kind}{self.size}" if self.kind != "stairs" else "stairs3"

    def is_goal(self, state: WorldState) -> bool:
        """The goal configuration, reached with the hand empty."""
        if state.held != NOT_HELD:
            return False
        if self.kind == "stack":
            return is_stack(state, self.size)
        if self.kind == "two_stacks":
            return is_two_stacks(state, self.size)
        if self.kind == "component":
            return is_component(state, self.size)
        return is_stairs(state)


TASK_KINDS = {"stack", "two_stacks", "component", "stairs"}


def parse_task(name: str) -> Task:
    """``"stack3"``, ``"two_stacks2"``, ``"component3"``, ``"stairs3"`` -> :class:`Task`."""
    for kind in sorted(TASK_KINDS, key=len, reverse=True):
        if name.startswith(kind) and name[len(kind):].isdigit():
            return Task(kind, int(name[len(kind):]))
    raise TaskError(f"unknown task name {name!r}; expected e.g. stack3, two_stacks2, component3, stairs3")


def sample_start(
    rng: np.random.Generator,
    workspace: Workspace,
    num_pucks: int,
    radius_range: tuple[float, float],
    task: Task,
    grid_size: int | None = None,
    max_tries: int = 200,
) -> WorldState:
    """All pucks on the table, not overlapping, inside the workspace, not a goal state.

    With ``grid_size`` C, pucks sit at distinct cell centres of a C x C grid.
    """
    lo, hi = radius_range
    for _ in range(max_tries):
        radii = rng.uniform(lo, hi, size=num_pucks) if hi > lo else np.full(num_pucks, lo)
        if grid_size is not None:
            cells = rng.choice(grid_size * grid_size, size=num_pucks, replace=False)
            cell = workspace.size / grid_size
            x = workspace.x_min + (cells % grid_size + 0.5) * cell
            y = workspace.y_max - (cells // grid_size + 0.5) * cell
            positions = np.column_stack([x, y])
        else:
            positions = _scatter(rng, workspace, radii)
            if positions is None:
                continue
        state = WorldState.on_table(positions, radii)
        if not task.is_goal(state):
            return state
    raise TaskError(
        f"could not sample a start state with num_pucks={num_pucks} and radii {radius_range} m "
        f"that is not already a goal of {task.name} in {max_tries} tries"
    )


def _scatter(rng: np.random.Generator, workspace: Workspace, radii: np.ndarray) -> np.ndarray | None:
    positions = np.zeros((len(radii), 2))
    half = workspace.size / 2
    for i, r in enumerate(radii):
        for _ in range(100):
            p = np.asarray(workspace.center) + rng.uniform(-half + r, half - r, size=2)
            if all(np.hypot(*(p - positions[j])) >= r + radii[j] for j in range(i)):
                positions[i] = p
                break
        else:
            return None
    return positions


def check_fits(workspace: Workspace, num_pucks: int, radius_range: tuple[float, float]) -> None:
    """Raise :class:`TaskError` naming the bad value if the pucks cannot fit the workspace."""
    lo, hi = radius_range
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0 or hi < lo:
        raise TaskError(f"radius range must satisfy 0 < min <= max, got {radius_range!r} m")
    if not isinstance(num_pucks, (int, np.integer)) or num_pucks < 1:
        raise TaskError(f"num_pucks must be a positive integer, got {num_pucks!r}")
    if 2 * hi > workspace.size:
        raise TaskError(f"radius {hi} m does not fit a {workspace.size} m workspace")
    # Random sequential packing stalls far below ~55% coverage; refuse clearly above that.
    coverage = num_pucks * np.pi * hi**2 / workspace.size**2
    if coverage > 0.4:
        raise TaskError(
            f"num_pucks={num_pucks} pucks of radius up to {hi} m cannot fit a "
            f"{workspace.size} m workspace (coverage {coverage:.0%} > 40%)"
        )
