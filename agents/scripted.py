"""A scripted solver that reaches the goal of every puck-world task from a start state.

It reads the true world state (not the image), so it is a reference policy for recordings,
tests and the demo, not a learner.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from sim import rules
from sim.errors import PucksError
from sim.state import NOT_HELD, ON_TABLE, WorldState
from sim.tasks import COMPONENT_GAP, Task
from sim.workspace import Workspace

Snap = Callable[[float, float], tuple[float, float]]


class SolverError(PucksError, RuntimeError):
    """The solver found no useful move (a state it was not designed for)."""


def _tallest(state: WorldState, stacks: list[list[int]], away_from: int | None = None) -> list[int]:
    """The tallest stack; ties go to the base farthest from puck ``away_from``, then the lowest index."""
    def key(s: list[int]) -> tuple:
        far = 0.0 if away_from is None else float(np.hypot(*(state.positions[s[0]] - state.positions[away_from])))
        return (len(s), far, -s[0])
    return max(stacks, key=key)


def _free_spot(state: WorldState, ws: Workspace, radius: float, near: int | None, rng: np.random.Generator,
               gap: float, snap: Snap, away_from: int | None = None) -> tuple[float, float]:
    """A table point for a puck of ``radius`` [m] that touches nothing: next to puck ``near``
    (rims ``gap / 2`` apart) when given, else anywhere, but clear of the pucks that a puck of
    ``radius`` on top of ``away_from`` would hit."""
    held = state.held
    probe = state.copy()
    for _ in range(400):
        if near is not None:
            angle = rng.uniform(0, 2 * np.pi)
            dist = state.radii[near] + radius + gap / 2
            x, y = state.positions[near] + dist * np.array([np.cos(angle), np.sin(angle)])
        else:
            half = ws.size / 2 - radius
            x, y = np.asarray(ws.center) + rng.uniform(-half, half, size=2)
        if not ws.contains_disc(x, y, radius):
            continue
        x, y = snap(x, y)
        if away_from is not None and np.hypot(x - state.positions[away_from, 0], y - state.positions[away_from, 1]) \
                < state.radii[away_from] + 2 * radius + 0.01:
            continue
        if held != NOT_HELD and rules.placement_target(probe, ws, x, y) == ON_TABLE:
            return float(x), float(y)
    raise SolverError("no free table spot found")


def scripted_point(state: WorldState, task: Task, ws: Workspace, rng: np.random.Generator,
                   grid_size: int | None = None, snap: Snap | None = None) -> tuple[float, float]:
    """The table point (x, y) [m] of the next pick or place towards ``task``'s goal.

    ``snap`` maps a point to the nearest point an action can reach (a pixel or cell centre);
    placements are checked at snapped points.
    """
    snap = snap or (lambda x, y: (x, y))
    stacks = state.stacks()
    holding = state.held != NOT_HELD
    if task.kind in ("stack", "two_stacks"):
        target = _tallest(state, stacks)
        done = None
        if task.kind == "two_stacks" and len(target) >= task.size:
            done = target
            rest = [s for s in stacks if s is not done]
            target = _tallest(state, rest, away_from=done[0]) if rest else done
        if holding:
            point = _onto_stack(state, ws, target, snap)
            if point is None:
                # blocked (for two stacks: the second base is too close to the first): put the
                # puck down on the table, clear of the finished stack, and try again from there
                away = done[0] if done is not None else None
                point = _free_spot(state, ws, state.radii[state.held], None, rng, 0.0, snap, away_from=away)
            return point
        # pick the top of the smallest stack that is not a target
        keep = {target[0]}
        if task.kind == "two_stacks":
            full = [s for s in stacks if len(s) >= task.size]
            keep |= {s[0] for s in full[:2]}
        donors = [s for s in stacks if s[0] not in keep]
        if not donors:  # a finished stack taller than needed gives its top puck
            donors = [s for s in stacks if len(s) > task.size]
        if not donors:
            raise SolverError("no puck left to move")
        donor = min(donors, key=lambda s: (len(s), s[0]))
        return tuple(state.positions[donor[-1]])
    if grid_size is not None:
        raise SolverError(f"the grid world has no scripted solver for {task.name}")
    gap = COMPONENT_GAP
    if task.kind == "component":
        if holding:
            for anchor in rng.permutation([s[0] for s in stacks]):
                try:
                    return _free_spot(state, ws, state.radii[state.held], int(anchor), rng, gap, snap)
                except SolverError:  # every spot beside this puck is taken or outside
                    continue
            return _free_spot(state, ws, state.radii[state.held], None, rng, gap, snap)
        stacked = [s for s in stacks if len(s) > 1]
        if stacked:
            return tuple(state.positions[stacked[0][-1]])
        anchor = stacks[0][0]
        loose = _farthest_from(state, anchor)
        return tuple(state.positions[loose])
    # stairs: a stack of two on the largest puck and a third puck next to its base
    if holding:
        two = [s for s in stacks if len(s) == 2]
        if two:
            return _free_spot(state, ws, state.radii[state.held], two[0][0], rng, gap, snap)
        base = max((s for s in stacks if len(s) == 1), key=lambda s: state.radii[s[0]])
        point = _onto_stack(state, ws, base, snap)
        if point is None:
            raise SolverError("no allowed point on the stairs base")
        return point
    tall = [s for s in stacks if len(s) > 2]
    if tall:
        return tuple(state.positions[tall[0][-1]])
    two = [s for s in stacks if len(s) == 2]
    singles = [s[0] for s in stacks if len(s) == 1]
    if two:
        return tuple(state.positions[_farthest_from(state, two[0][0], among=singles)])
    largest = max(singles, key=lambda i: state.radii[i])
    smallest = min((i for i in singles if i != largest), key=lambda i: state.radii[i])
    return tuple(state.positions[smallest])


def _onto_stack(state: WorldState, ws: Workspace, stack: list[int], snap: Snap) -> tuple[float, float] | None:
    """A point on top of ``stack`` where the held puck may go: the base centre, or, where that
    footprint would leave the workspace, the nearest allowed point towards the centre; None if
    there is none."""
    base = state.positions[stack[0]]
    inward = np.asarray(ws.center) - base
    norm = np.hypot(*inward)
    direction = inward / norm if norm > 0 else np.zeros(2)
    reach = min(state.radii[i] for i in stack)
    for step in np.linspace(0.0, reach, 12):
        x, y = snap(*(base + step * direction))
        if rules.placement_target(state, ws, x, y) == stack[-1]:
            return float(x), float(y)
    return None


def _farthest_from(state: WorldState, anchor: int, among: list[int] | None = None) -> int:
    if among is None:
        among = [s[0] for s in state.stacks() if s[0] != anchor]
    d = [np.hypot(*(state.positions[i] - state.positions[anchor])) for i in among]
    return among[int(np.argmax(d))]


def scripted_action(env, rng: np.random.Generator) -> int:
    """The next action of the scripted solver in a :class:`~envs.pucks.PuckWorldEnv`."""
    inner = env.unwrapped
    def snap(x: float, y: float) -> tuple[float, float]:
        return inner.action_to_world(inner.world_to_action(x, y))

    x, y = scripted_point(inner.state, inner.task, inner.workspace, rng, inner.grid_size, snap)
    return inner.world_to_action(x, y)
