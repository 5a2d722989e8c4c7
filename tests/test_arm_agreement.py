"""The arm executor (UR5 + physics) agrees with the kinematic executor (rules) on random
(scene, action) pairs drawn where outcomes are decided: puck centres, rims, empty table,
stack tops, overhangs, collisions and the workspace border."""

from __future__ import annotations

import numpy as np
import pytest

from sim import rules
from sim.state import WorldState
from sim.tasks import Task, sample_start
from sim.workspace import Workspace
from skills.arm_executor import ArmExecutor
from skills.kinematic import KinematicExecutor

NUM_PUCKS = 4
NUM_PAIRS = 200
TIMESTEP = 0.004
KNIFE_EDGE = 0.001
"""Band [m] around a rim where rules and physics may legitimately differ (see below)."""
WS = Workspace()


def _snap(x: float, y: float) -> tuple[float, float]:
    """The centre of the pixel containing (x, y), clipped into the workspace (env actions)."""
    row, col = WS.world_to_pixel(x, y)
    r = int(np.clip(np.floor(row + 0.5), 0, WS.resolution - 1))
    c = int(np.clip(np.floor(col + 0.5), 0, WS.resolution - 1))
    px, py = WS.pixel_to_world(r, c)
    return float(px), float(py)


def random_scene(rng: np.random.Generator, holding: bool) -> WorldState:
    """Random table pucks, a few random rule-valid stackings, optionally a puck in the hand."""
    state = sample_start(rng, WS, NUM_PUCKS, (0.028, 0.044), Task("stack", NUM_PUCKS))
    for _ in range(int(rng.integers(0, 4))):
        tops = [s[-1] for s in state.stacks()]
        a, b = rng.choice(tops, size=2, replace=False)
        picked, ok = rules.pick(state, *state.positions[a])
        if not ok:
            continue
        off = rng.uniform(-1, 1, 2) * 0.5 * min(state.radii[b], 0.02)
        placed, ok = rules.place(picked, WS, *(state.positions[b] + off))
        if ok:
            state = placed
    if holding:
        tops = [s[-1] for s in state.stacks()]
        state, _ = rules.pick(state, *state.positions[rng.choice(tops)])
    return state


def random_pick(rng: np.random.Generator, state: WorldState) -> tuple[str, float, float]:
    kind = rng.choice(["centre", "rim", "table", "carrier_rim"], p=[0.35, 0.3, 0.2, 0.15])
    i = int(rng.integers(state.num_pucks))
    if kind == "table":
        x, y = rng.uniform(-WS.size / 2, WS.size / 2, 2)
    elif kind == "centre":
        x, y = state.positions[i] + rng.normal(0, 0.004, 2)
    else:
        carriers = np.flatnonzero(state.carrier_mask())
        if kind == "carrier_rim" and len(carriers):
            i = int(rng.choice(carriers))
        ang = rng.uniform(0, 2 * np.pi)
        d = state.radii[i] + rng.uniform(-0.008, 0.006)
        x, y = state.positions[i] + d * np.array([np.cos(ang), np.sin(ang)])
    return str(kind), *_snap(x, y)


def random_place(rng: np.random.Generator, state: WorldState) -> tuple[str, float, float]:
    kind = rng.choice(["table", "stack", "overhang", "collide", "border"], p=[0.25, 0.3, 0.2, 0.15, 0.1])
    r = state.radii[state.held]
    present = np.flatnonzero(state.levels >= 0)
    tops = [s[-1] for s in state.stacks()]
    if kind == "table":
        x, y = rng.uniform(-WS.size / 2 + r, WS.size / 2 - r, 2)
    elif kind == "stack":
        j = int(rng.choice(tops))
        x, y = state.positions[j] + rng.normal(0, 0.006, 2)
    elif kind == "overhang":
        j = int(rng.choice(tops))
        ang = rng.uniform(0, 2 * np.pi)
        d = state.radii[j] + rng.uniform(-0.01, 0.01)
        x, y = state.positions[j] + d * np.array([np.cos(ang), np.sin(ang)])
    elif kind == "collide":
        j = int(rng.choice(present))
        ang = rng.uniform(0, 2 * np.pi)
        d = state.radii[j] + r + rng.uniform(-0.015, 0.004)
        x, y = state.positions[j] + d * np.array([np.cos(ang), np.sin(ang)])
    else:
        side = rng.integers(4)
        t = rng.uniform(-WS.size / 2, WS.size / 2)
        e = WS.size / 2 - r + rng.uniform(-0.006, 0.006)
        x, y = [(e, t), (-e, t), (t, e), (t, -e)][side]
    return str(kind), *_snap(x, y)


def near_rim(state: WorldState, x: float, y: float, holding: bool) -> bool:
    """Whether (x, y) lies within KNIFE_EDGE of the rim of a puck that decides the outcome.

    A pick within a fraction of a mm of a rim depends on the cup's 0.1 mm tracking error, so
    disagreements there are expected to be rare; they are reported, never excused. (A puck
    placed < 1 mm inside its support's rim used to tip over in physics while the rules
    called it stable; the rules now require ``rules.STABILITY_MARGIN``.)
    """
    d = np.hypot(state.positions[:, 0] - x, state.positions[:, 1] - y)
    present = state.levels >= 0
    return bool(np.any(present & (np.abs(d - state.radii) < KNIFE_EDGE)))


def same_outcome(a, b) -> tuple[bool, float]:
    """(same success and stacks, largest position difference [m] of present pucks)."""
    if a.succeeded != b.succeeded:
        return False, np.inf
    sa, sb = a.state, b.state
    same = sa.held == sb.held and np.array_equal(sa.support, sb.support) and np.array_equal(sa.levels, sb.levels)
    mask = sa.levels >= 0
    err = float(np.max(np.hypot(*(sa.positions[mask] - sb.positions[mask]).T))) if mask.any() else 0.0
    return same, err


@pytest.fixture(scope="module", params=["rules", "physics"])
def executors(request):
    """The arm with each placement check: the rules' safety refusal before moving, or none
    (physics alone decides; only the workspace border is then beyond what physics can see)."""
    arm = ArmExecutor(WS, NUM_PUCKS, timestep=TIMESTEP, place_check=request.param)
    yield arm, KinematicExecutor(WS, NUM_PUCKS)
    arm.close()


def test_arm_agrees_with_kinematic(executors) -> None:
    arm, kin = executors
    rng = np.random.default_rng(20240605)
    agree, disagreements, errors, kinds, edge = 0, [], [], {}, 0
    for k in range(NUM_PAIRS):
        holding = bool(k % 2)
        state = random_scene(rng, holding)
        kind, x, y = random_place(rng, state) if holding else random_pick(rng, state)
        arm.reset(state)
        out_arm = arm.execute(state, x, y)
        out_kin = kin.execute(state, x, y)
        same, err = same_outcome(out_arm, out_kin)
        key = ("place " if holding else "pick ") + kind
        kinds.setdefault(key, [0, 0])
        kinds[key][1] += 1
        if same and err <= 0.003:
            agree += 1
            kinds[key][0] += 1
            if out_arm.succeeded:
                errors.append(err)
        else:
            edge += near_rim(state, x, y, holding)
            disagreements.append((k, key, round(x, 4), round(y, 4), out_arm.succeeded, out_arm.reason,
                                  out_kin.succeeded, round(err * 1000, 2)))
            disagreements[-1] = (*disagreements[-1][:-1], f"{disagreements[-1][-1]} (near rim: {near_rim(state, x, y, holding)})")
    print(f"\nagreement {agree}/{NUM_PAIRS}; per kind (agree/total): {kinds}")
    if errors:
        print(f"placed/read-back position error vs kinematic: mean {np.mean(errors)*1000:.2f} mm, "
              f"max {np.max(errors)*1000:.2f} mm")
    for d in disagreements:
        print("DISAGREEMENT pair %d %s at (%.4f, %.4f): arm %s (%s) kinematic %s, err %s mm" % d)
    print(f"{edge} of {len(disagreements)} disagreements lie within {KNIFE_EDGE * 1000:.0f} mm of a rim")
    assert agree >= 0.99 * NUM_PAIRS, disagreements
