"""The exact partition of a puck task, made from the world's rules: the reference a learnt
partition (OPI's, through g) is measured against.

States come from episodes of a mixed policy (:func:`generate_states`: the scripted solver half the
time, else a random *outcome*: one of the state's distinct outcomes drawn uniformly, then one of its
pixels), so goal-near states and every kind of action occur. Every pixel action of every state is
resolved with the world rules (:mod:`sim.rules`, the kinematic executor's). A world state's
*descriptor* is (hand state, stack heights, which stack bases are neighbours, i.e. rims within
:data:`sim.tasks.COMPONENT_GAP`), canonical under relabelling the stacks; it decides every task's
goal, and :class:`Descriptors` refines it where the next step's outcomes depend on distances it does
not keep. The finite MDP whose states are these keys and whose actions are the outcome keys seen
from them (closed: an outcome never seen as a state is resolved from its concrete outcome state) is
minimised exactly (:func:`abstraction.exact.minimize`): its coarsest reward-respecting SSP partition
is the reference (:func:`build_reference`, :func:`exact_reference`). The block of a pair (s, a) is
that of (key(s), key(outcome of a in s)), the block of its true outcome
(:meth:`Reference.label_map`).

Used by the g benchmark (``benchmarks/g_accuracy.py``), the exact-source options probe
(``benchmarks/options_vs_dqn.py``) and the partition agreement (:mod:`experiments.agreement`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from abstraction.exact import MinimizationResult, minimize
from abstraction.quotient import QuotientMDP, QuotientValues
from agents.scripted import scripted_action
from sim import rules
from sim.heightmap import rasterize
from sim.heights import to_millimetres
from sim.seeding import make_rng
from sim.state import NOT_HELD, WorldState
from sim.tasks import COMPONENT_GAP

GAMMA = 0.9
"""Discount of the reference quotient MDP's values."""
GOAL_REWARD = 10.0
"""Reward of an action that reaches the goal (the pucks world's)."""


def descriptor(state: WorldState, gap: float = COMPONENT_GAP) -> tuple:
    """(hand state, stack heights, neighbouring stack bases), minimal over stack relabellings."""
    stacks = state.stacks()
    n = len(stacks)
    heights = [len(s) for s in stacks]
    bases = [s[0] for s in stacks]
    pos, rad = state.positions, state.radii
    adj = [[False] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1, n):
            a, b = bases[i], bases[j]
            near = float(np.hypot(*(pos[a] - pos[b]))) <= rad[a] + rad[b] + gap  # sim.tasks._neighbours
            adj[i][j] = adj[j][i] = near
    best = None
    for perm in itertools.permutations(range(n)):
        key = (tuple(heights[p] for p in perm),
               tuple(adj[perm[i]][perm[j]] for i in range(n) for j in range(i + 1, n)))
        if best is None or key < best:
            best = key
    return (state.holding, best)


@dataclass
class Outcomes:
    """The kinds of outcome of every action of one state under the world rules, each resolved once.

    A kind's key is ``("noop",)``, ``("pick", i)``, ``("on", i)`` (placed on the stack whose top is
    i) or ``("table", m)`` (placed on the table next to the stack bases in bit mask m); actions of
    one kind have outcomes of one descriptor. Kinds are in the order of their first action."""

    keys: list[tuple]
    kind: np.ndarray
    """(A,) index into ``keys`` of every action."""
    states: list[WorldState | None]
    """The outcome of each kind (its first action applied; None: a no-op)."""


def outcome_groups(state: WorldState, workspace: Any, action_xy: np.ndarray) -> Outcomes:
    """Every action's kind of outcome (the rule maps, :func:`sim.rules.pick_targets` and
    :func:`sim.rules.placement_targets`), and the outcome of each kind."""
    xy = np.asarray(action_xy, dtype=np.float64)
    n = state.num_pucks
    if state.held == NOT_HELD:
        codes = rules.pick_targets(state, xy) + 1  # 0: no-op, 1 + i: pick puck i
    else:
        targets = rules.placement_targets(state, workspace, xy)
        r = state.radii[state.held]
        mask = np.zeros(len(xy), dtype=np.int64)
        for j, b in enumerate(s[0] for s in state.stacks()):
            near = np.hypot(xy[:, 0] - state.positions[b, 0], xy[:, 1] - state.positions[b, 1]) \
                <= state.radii[b] + r + COMPONENT_GAP
            mask |= near.astype(np.int64) << j
        # 0: no-op, 1 + i: onto the stack topped by i, 1 + n + m: the table beside bases m
        codes = np.where(targets == rules.NO_PLACE, 0, np.where(targets == rules.ON_TABLE, 1 + n + mask, 1 + targets))
    _, first, inverse = np.unique(codes, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    keys: list[tuple] = []
    states: list[WorldState | None] = []
    for i in first[order].tolist():
        code = int(codes[i])
        if code == 0:
            keys.append(("noop",))
            states.append(None)
            continue
        if state.held == NOT_HELD:
            keys.append(("pick", code - 1))
        else:
            keys.append(("on", code - 1) if code <= n else ("table", code - 1 - n))
        new, ok = rules.apply(state, workspace, float(xy[i, 0]), float(xy[i, 1]))
        assert ok, f"outcome {keys[-1]} did not apply"
        states.append(new)
    return Outcomes(keys, rank[inverse.reshape(-1)], states)


class Descriptors:
    """Abstract states: ids of state keys, with a representative world state and a goal flag.

    A hand-empty state's key is its :func:`descriptor`. A holding state's key adds the set of
    descriptors its placements can reach (``refine_holding``): whether, say, two table pucks
    can still be bridged into a component by the held one depends on distances the descriptor
    does not keep, and without it the quotient MDP would value such a state by the best state
    that shares its descriptor.

    A hand-empty state's key adds, with ``refine_empty``, the set of keys its picks reach. Every
    stack top can be picked, but which of those picks leaves a pair that one placement joins
    depends on distances too: three apart pucks where no pick does share their descriptor with
    three apart pucks where one does, and without the refinement the quotient values a no-op of
    the first kind as one of the second (the oracle g's policy then repeats that no-op:
    REPRODUCTION.md, "the reference's own ceiling")."""

    def __init__(self, is_goal: Callable[[WorldState], bool], workspace: Any, action_xy: list | np.ndarray,
                 refine_holding: bool = True, refine_empty: bool = False) -> None:
        self.is_goal = is_goal
        self.workspace = workspace
        self.action_xy = np.asarray(action_xy, dtype=np.float64)  # (A, 2) [m]: the rule maps take arrays
        self.refine_holding = refine_holding
        self.refine_empty = refine_empty
        self._keys: dict[bytes, tuple] = {}  # a refined key costs an outcome map or more: made once a state
        self.ids: dict[tuple, int] = {}
        self.goal: list[bool] = []
        self.rep: list[WorldState] = []

    def __len__(self) -> int:
        return len(self.goal)

    def copy(self) -> "Descriptors":
        out = Descriptors(self.is_goal, self.workspace, self.action_xy, self.refine_holding, self.refine_empty)
        out.ids, out.goal, out.rep = dict(self.ids), list(self.goal), list(self.rep)
        out._keys = self._keys  # keys depend on the state alone, so copies may share them
        return out

    def key(self, state: WorldState, outcomes: Outcomes | None = None) -> tuple:
        if not (self.refine_empty or self.refine_holding):
            return descriptor(state)
        ident = b"".join(np.ascontiguousarray(a).tobytes() for a in
                         (state.positions, state.radii, state.support, state.levels, np.int64(state.held)))
        got = self._keys.get(ident)
        if got is None:
            got = self._keys[ident] = self._key(state, outcomes)
        return got

    def _key(self, state: WorldState, outcomes: Outcomes | None) -> tuple:
        base = descriptor(state)
        empty = state.held == NOT_HELD
        if not (self.refine_empty if empty else self.refine_holding):
            return base
        if outcomes is None:
            outcomes = outcome_groups(state, self.workspace, self.action_xy)
        if empty:  # a pick's outcome holds a puck, so its own key never recurses further
            return (base, frozenset(("self",) if new is None else self.key(new) for new in outcomes.states))
        return (base, frozenset(base if new is None else descriptor(new) for new in outcomes.states))

    def add(self, state: WorldState, outcomes: Outcomes | None = None) -> int:
        key = self.key(state, outcomes)
        got = self.ids.get(key)
        if got is None:
            got = self.ids[key] = len(self.goal)
            self.goal.append(bool(self.is_goal(state)))
            self.rep.append(state.copy())
        return got

    def find(self, state: WorldState) -> int:
        """The id of ``state``'s key, -1 if never added."""
        return self.ids.get(self.key(state), -1)


def outcome_map(state: WorldState, desc: Descriptors) -> np.ndarray:
    """``(A,)`` abstract-state id of the outcome of every action (each outcome kind resolved once)."""
    outcomes = outcome_groups(state, desc.workspace, desc.action_xy)
    own = desc.add(state, outcomes)
    ids = np.array([own if new is None else desc.add(new) for new in outcomes.states], dtype=np.int64)
    return ids[outcomes.kind]


# ---------------------------------------------------------------------- states
@dataclass
class StateRecord:
    world: WorldState
    heightmap: np.ndarray  # (R, R) uint16 mm
    holding: int
    desc: int
    outcomes: np.ndarray  # (A,) outcome descriptor ids
    action: int = -1
    """The action the generating episode took in this state (-1: none recorded)."""


def record(state: WorldState, env: Any, desc: Descriptors) -> StateRecord:
    u = env.unwrapped
    heights, _ = rasterize(state, u.workspace)
    outcomes = outcome_map(state, desc)
    return StateRecord(state.copy(), to_millimetres(heights, np.uint16), state.holding, desc.add(state),
                       outcomes)


def generate_states(env: Any, n: int, rng: np.random.Generator, desc: Descriptors,
                    scripted_prob: float = 0.5, *, whole_episodes: bool = False,
                    scripted_epsilon: float = 0.0) -> list[StateRecord]:
    """``n`` states from episodes of the mixed policy (the state before each step), each with the
    action taken in it. The policy mixes the scripted solver and random outcomes per step, or
    with ``whole_episodes`` per episode (the scripted ones taking a uniformly random pixel with
    probability ``scripted_epsilon``, drawn only when it is > 0)."""
    out: list[StateRecord] = []
    num_actions = len(env.unwrapped._action_xy)
    while len(out) < n:
        env.reset(seed=int(rng.integers(2**31 - 1)))
        scripted_episode = whole_episodes and rng.random() < scripted_prob
        while len(out) < n:
            rec = record(env.unwrapped.state, env, desc)
            out.append(rec)
            scripted = scripted_episode if whole_episodes else rng.random() < scripted_prob
            if scripted and scripted_epsilon > 0 and rng.random() < scripted_epsilon:
                action = int(rng.integers(num_actions))
            elif scripted:
                action = scripted_action(env, rng)
            else:
                kinds = np.unique(rec.outcomes)
                pick = kinds[rng.integers(len(kinds))]
                cand = np.flatnonzero(rec.outcomes == pick)
                action = int(cand[rng.integers(len(cand))])
            rec.action = action
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    return out


# ---------------------------------------------------------------------- the reference
@dataclass
class Reference:
    """The reference partition of one task at one resolution and its solved quotient MDP."""

    desc: Descriptors
    table: np.ndarray  # (D, D) block of (descriptor, outcome descriptor); -1 unseen
    minimization: MinimizationResult
    quotient: QuotientMDP
    values: QuotientValues
    workspace: Any
    action_xy: list
    num_descriptors: int

    @property
    def num_blocks(self) -> int:
        return self.minimization.num_sa_blocks

    @property
    def rewarding(self) -> np.ndarray:
        """``(num_blocks,)`` 1 for a block whose actions reach the goal, else 0: the reward
        partition (OPI's first iteration) as a map from reference blocks."""
        return (self.quotient.block_reward > 0).astype(np.int64)

    def labels(self, rec: StateRecord) -> np.ndarray:
        """``(A,)`` true block of every action of a recorded state (-1: not in the reference)."""
        d = rec.desc
        out = np.full(len(rec.outcomes), -1, dtype=np.int64)
        if d >= len(self.table):
            return out
        ok = rec.outcomes < self.table.shape[1]
        out[ok] = self.table[d, rec.outcomes[ok]]
        return out

    def label_of(self, state: WorldState, action: int) -> int:
        """True block of one action of any state (-1: a descriptor pair the reference never saw)."""
        d = self.desc.find(state)
        x, y = self.action_xy[action]
        new, _ = rules.apply(state, self.workspace, x, y)
        if new is state:  # a no-op
            return -1 if d < 0 or d >= len(self.table) else int(self.table[d, d])
        d2 = self.desc.find(new)
        if d < 0 or d2 < 0 or d >= len(self.table) or d2 >= self.table.shape[1]:
            return -1
        return int(self.table[d, d2])

    def label_map(self, state: WorldState) -> np.ndarray:
        """True block of every action of any state (outcomes resolved; unseen pairs -1)."""
        probe = self.desc.copy()
        outcomes = outcome_map(state, probe)
        d = probe.find(state)
        out = np.full(len(outcomes), -1, dtype=np.int64)
        if 0 <= d < len(self.table):
            ok = outcomes < self.table.shape[1]
            out[ok] = self.table[d, outcomes[ok]]
        return out


def build_reference(env: Any, records: list[StateRecord], desc: Descriptors, *,
                    max_closure: int = 2000) -> tuple[Reference, list[StateRecord]]:
    """Minimise the descriptor MDP of ``records`` (closed over outcomes); returns the reference
    and the states added for the closure."""
    sources: dict[int, set[int]] = {}
    for rec in records:
        sources.setdefault(rec.desc, set()).update(np.unique(rec.outcomes).tolist())
    added: list[StateRecord] = []
    while True:
        missing = [d for d in range(len(desc)) if d not in sources and not desc.goal[d]]
        if not missing or len(added) >= max_closure:
            break
        for d in missing:
            rec = record(desc.rep[d], env, desc)
            added.append(rec)
            sources.setdefault(rec.desc, set()).update(np.unique(rec.outcomes).tolist())
    num = len(desc)
    width = max((len(v) for v in sources.values()), default=1)
    nxt = np.full((num, max(width, 1)), -1, dtype=np.int64)
    rew = np.zeros(nxt.shape)
    goal = np.asarray(desc.goal, dtype=bool)
    for d, outs in sources.items():
        outs_sorted = sorted(outs)
        nxt[d, : len(outs_sorted)] = outs_sorted
        rew[d, : len(outs_sorted)] = np.where(goal[outs_sorted], GOAL_REWARD, 0.0)
    result = minimize(nxt, rew, goal)
    table = np.full((num, num), -1, dtype=np.int64)
    rows, cols = np.nonzero(nxt >= 0)
    table[rows, nxt[rows, cols]] = result.sa_blocks[rows, cols]
    quotient = QuotientMDP.from_minimization(nxt, rew, result, goal)
    values = quotient.value_iteration(GAMMA)
    u = env.unwrapped
    return Reference(desc, table, result, quotient, values, u.workspace, u._action_xy, num), added


def held_batch(records: list[StateRecord]) -> dict[str, np.ndarray]:
    """The observations of ``records`` as a state batch for g (height maps in mm, hand flags)."""
    return {"heightmap": np.stack([r.heightmap for r in records]),
            "holding": np.array([r.holding for r in records], dtype=np.int8)}


def exact_reference(source: Any, others: list[Any] = (), *, states: int = 400, seed: int = 0) -> Reference:
    """The exact partition of the ``source`` env's task over ``states`` states of its own episodes
    and as many of each env in ``others`` (the scenes a partition of it will act in), all from the
    mixed policy (:func:`generate_states`, each env's own scripted solver), holding and hand-empty
    keys refined.

    With both refinements a key keeps which placements its state's geometry refuses, and the
    coarsest homomorphism separates states whose sets of reachable blocks differ. Over three-puck
    scenes that leaves stack's and stairs' partitions as the plain descriptors give them; over
    four-puck scenes refusals are common and the partition is far finer (stack3 over its own
    scenes and the 2 + 2 target's: 292 blocks over 316 descriptors, against 11 with either
    refinement alone), so a learnt partition scores near 0 against it there (REPRODUCTION.md,
    "Fourth predictions")."""
    u = source.unwrapped
    desc = Descriptors(u.task.is_goal, u.workspace, u._action_xy, refine_holding=True, refine_empty=True)
    rng = make_rng(seed * 1000 + 7)
    records = generate_states(source, states, rng, desc)
    for env in others:
        records += generate_states(env, states, rng, desc)
    reference, _ = build_reference(source, records, desc)
    return reference


def describe(desc: tuple) -> str:
    """A :func:`descriptor` in words: hand, stack heights, neighbouring stack pairs (stack indices
    after the canonical relabelling)."""
    holding, (heights, adjacent) = desc
    n = len(heights)
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    near = [f"{i}-{j}" for (i, j), a in zip(pairs, adjacent) if a]
    return (f"{'full' if holding else 'empty'} | stacks {','.join(map(str, heights))} | "
            f"{'touching ' + ' '.join(near) if near else 'apart'}")
