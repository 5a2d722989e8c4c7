"""Options against a DQN from scratch at a small scale (issue 18: "a test on a small scale shows
options beating DQN"), with an exact source abstraction, in the grid world or the pixel world.

The options come from the exact quotient of 2-puck stacking (abstract states: hand empty, holding,
goal) acting through an oracle g that labels every action by the world's rules (pick a puck, place
on a puck, place on the table, nothing), so what is measured is the options agent itself, not OPI
or g. Target: stacking ``--pucks`` pucks, in a ``--grid`` x ``--grid`` grid or, with
``--resolution R``, on the pixel world's 0.448 m table seen at R x R pixels (there also
``--target stairs`` or ``component``). Both agents use
``TransferConfig.thesis`` (the original DQN rules) with epsilon over ``--exploration-steps``
(default half the run); every run goes the whole budget unless ``--stop-at-threshold`` ends it at
its first 80% window. With ``--source component`` (or ``stack``, ``stairs``; pixel world only)
the options are instead those of the exact partition of that 3-puck task, made as
:mod:`benchmarks.g_accuracy` makes its reference (the descriptor MDP under the source's goal,
minimised) over states of the source's episodes and of the target's, acting through
:class:`ReferenceOracle`: Table 4.1's rows from 3-puck sources with OPI and g out of the loop.
Prints one line per (seed, method): goal episodes, the last 50 episodes' goal
rate and the first 80% window; ``--out`` writes them (and the episode curves) as JSON, ``--rerun``
records the options agent's first episodes.

Run: ``.venv/bin/python -m benchmarks.options_vs_dqn --grid 4 --pucks 3 --steps 1500 --seeds 1``
(about 5 minutes a run on one core of a CPU without bf16 units), or in the pixel world
``--resolution 56 --steps 10000 --methods options,block_options,dqn``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

import gymnasium as gym

from abstraction.classifiers.base import StateActionClassifier
from abstraction.classifiers.training import unpack_states
from abstraction.quotient import QuotientMDP
from sim import rules
from sim.atomic import atomic_write_bytes
from sim.heights import to_millimetres
from sim.state import NOT_HELD

PICK, PLACE_ON_PUCK, NOTHING, PLACE_ON_TABLE = range(4)
"""The state-action blocks of 2-puck stacking."""
EMPTY, HOLDING, GOAL = range(3)
"""Its abstract states."""


class GridOracle(StateActionClassifier):
    """g's exact blocks of stacking in a C x C grid, read off the height map."""

    def __init__(self, grid: int) -> None:
        super().__init__(grid * grid)
        self.grid = grid
        self.num_classes = 4

    def _fit(self, states: Any, actions: np.ndarray, labels: np.ndarray, num_classes: int, *, seed: int) -> None:
        raise NotImplementedError("the oracle is exact; it is never trained")

    def _predict_proba(self, states: Any) -> np.ndarray:
        h, hold = unpack_states(states)
        n, r = h.shape[0], h.shape[1]
        cell = r // self.grid
        occupied = h.reshape(n, self.grid, cell, self.grid, cell).max(axis=(2, 4)).reshape(n, -1) > 0.005
        block = np.where(hold[:, None] == 1, np.where(occupied, PLACE_ON_PUCK, PLACE_ON_TABLE),
                         np.where(occupied, PICK, NOTHING))
        return np.eye(4, dtype=np.float32)[block]


class RuleOracle(StateActionClassifier):
    """g's exact 2-puck stacking blocks of every action under the world rules (:mod:`sim.rules`),
    for the observations :class:`Labelled` shows it: a pick that takes a puck, a place on a puck, a
    place on the table, anything else (a no-op). On a scene with more pucks a place on a stack of
    any height is "place on a puck", as the source's g would see it. The labels of a state are
    worked out when g is first asked about it (the DQN's own steps never ask); an action
    :meth:`labels` gives -1 (a block it does not know) gets a uniform row."""

    def __init__(self, num_actions: int, remember: int = 8, num_classes: int = 4) -> None:
        super().__init__(num_actions)
        self.num_classes = num_classes
        self.remember = remember
        self.seen: dict[bytes, tuple[Any, np.ndarray | None]] = {}
        self._workspace: Any = None
        self._xy: np.ndarray | None = None  # (A, 2) table point of every action [m]

    @staticmethod
    def _key(heightmap: np.ndarray, holding: int) -> bytes:
        return np.ascontiguousarray(to_millimetres(heightmap, np.uint16)).tobytes() + bytes([int(holding)])

    def show(self, env: Any, obs: dict[str, Any]) -> None:
        """Remember ``env``'s current state as the one ``obs`` shows."""
        u = env.unwrapped
        if self._xy is None:
            self._workspace = u.workspace
            self._xy = np.array([u.action_to_world(a) for a in range(self.num_actions)])
        key = self._key(obs["heightmap"], obs["holding"])
        self.seen.pop(key, None)
        self.seen[key] = (u.state.copy(), None)
        while len(self.seen) > self.remember:  # only the current and next observations are asked for
            self.seen.pop(next(iter(self.seen)))

    def labels(self, state: Any) -> np.ndarray:
        """(A,) block of every action in world state ``state``."""
        xy, ws = self._xy, self._workspace
        if state.held == NOT_HELD:
            return np.where(rules.pick_targets(state, xy) >= 0, PICK, NOTHING).astype(np.int64)
        targets = rules.placement_targets(state, ws, xy)
        return np.select([targets == rules.NO_PLACE, targets == rules.ON_TABLE], [NOTHING, PLACE_ON_TABLE],
                         PLACE_ON_PUCK).astype(np.int64)

    def _fit(self, states: Any, actions: np.ndarray, labels: np.ndarray, num_classes: int, *, seed: int) -> None:
        raise NotImplementedError("the oracle is exact; it is never trained")

    def _predict_proba(self, states: Any) -> np.ndarray:
        h, hold = unpack_states(states)
        out = np.empty((len(h), self.num_actions, self.num_classes), np.float32)
        for i in range(len(h)):
            key = self._key(h[i], int(hold[i]))
            if key not in self.seen:
                raise KeyError("RuleOracle was asked about an observation its Labelled env never showed")
            state, labels = self.seen[key]
            if labels is None:
                labels = self.labels(state)
                self.seen[key] = (state, labels)
            out[i] = np.where(labels[:, None] >= 0, np.eye(self.num_classes, dtype=np.float32)[labels],
                              np.float32(1.0 / self.num_classes))
        return out


class ReferenceOracle(RuleOracle):
    """g that labels every action by its block in the exact partition of a 3-puck source task
    (:func:`reference_source`), for the observations :class:`Labelled` shows it; counts the
    actions whose (state, outcome) pair the partition never saw (they get uniform rows)."""

    def __init__(self, num_actions: int, reference: Any, remember: int = 8) -> None:
        super().__init__(num_actions, remember, num_classes=reference.num_blocks)
        self.reference = reference
        self.labelled_actions = 0
        self.unknown_actions = 0

    def labels(self, state: Any) -> np.ndarray:
        out = self.reference.label_map(state)
        self.labelled_actions += int(out.size)
        self.unknown_actions += int((out < 0).sum())
        return out


def reference_source(task: str, target: Any, resolution: int, pucks: int, *, states: int = 400,
                     seed: int = 0) -> Any:
    """The exact partition of the source ``task`` (``pucks`` pucks at ``resolution`` px): the
    :func:`experiments.exact_reference.exact_reference` of its env over its own and the
    ``target`` env's episodes."""
    from envs.task_table import TaskSpec
    from experiments.exact_reference import exact_reference

    source = TaskSpec(task, num_pucks=pucks, resolution=resolution).make()
    reference = exact_reference(source, [target], states=states, seed=seed)
    source.close()
    return reference


class Labelled(gym.Wrapper):
    """An env that has ``oracle`` label every observation it returns."""

    def __init__(self, env: Any, oracle: RuleOracle) -> None:
        super().__init__(env)
        self.oracle = oracle

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self.oracle.show(self.env, obs)
        return obs, info

    def step(self, action: int):
        obs, *rest = self.env.step(action)
        self.oracle.show(self.env, obs)
        return (obs, *rest)


def stacking_quotient() -> QuotientMDP:
    """The exact quotient MDP of 2-puck stacking."""
    membership = np.zeros((3, 4), dtype=bool)
    membership[EMPTY, [PICK, NOTHING]] = True
    membership[HOLDING, [PLACE_ON_PUCK, PLACE_ON_TABLE]] = True
    return QuotientMDP(membership, np.array([False, False, True]), block_next=np.array([HOLDING, GOAL, EMPTY, EMPTY]),
                       block_reward=np.array([0.0, 10.0, 0.0, 0.0]))


SOURCES = ("stack2", "stack", "component", "stairs")
"""Where the options come from: ``stack2``, the hand-made exact quotient of 2-puck stacking
(:func:`stacking_quotient`, g :class:`RuleOracle`); the others, the exact partition of that
3-puck task (:func:`reference_source`, g :class:`ReferenceOracle`; pixel world only)."""

METHODS = ("options", "block_options", "dqn")
"""``options``: one option per abstract state, capped at 10 steps (the thesis's text);
``block_options``: one per state-action block, uncapped (the original code); ``dqn``: from scratch."""


UNKNOWN_GATE = 0.5
"""T_c of the options of a 3-puck source: :class:`ReferenceOracle` gives a known pair a one-hot row
(confidence 1) and an unknown one a uniform row (1/K, at most 1/3 with K >= 3 blocks), so at 0.5
the options project and act on the known pairs alone (at T_c 0 an unknown row's argmax, block 0,
would enter a state's block set)."""

TARGETS = ("stack", "stairs", "component")
"""Target tasks (the grid world: stack only)."""

_REFERENCES: dict[tuple[str, str, int, int, int], Any] = {}
"""The source partitions this process made, by (source, target, resolution, pucks, states): one
per run of the script, shared by its seeds and methods."""


def make_env(grid: int | None, resolution: int, pucks: int, target: str = "stack") -> Any:
    """The target env: stacking ``pucks`` in a ``grid`` x ``grid`` grid, or (``grid`` None) the
    ``target`` task (:data:`TARGETS`) with ``pucks`` pucks on the pixel world's table at
    ``resolution`` px."""
    from envs.task_table import TaskSpec

    if target not in TARGETS or (grid is not None and target != "stack"):
        raise ValueError(f"unknown target {target!r}; expected one of {TARGETS} (the grid world: stack)")
    if grid is not None:
        return TaskSpec("pucks/GridStack-v0", num_pucks=pucks, grid_size=grid).make()
    return TaskSpec(target, num_pucks=pucks, resolution=resolution).make()


def run(method: str, grid: int | None, pucks: int, steps: int, seed: int, *, resolution: int = 56,
        exploration_steps: int | None = None, beta_anneal_steps: int | None = None,
        stop_at_threshold: bool = False, on_step: Any = None, source: str = "stack2",
        reference_states: int = 400, target: str = "stack", checkpoint_dir: Path | None = None) -> dict[str, Any]:
    """One run of ``method`` (:data:`METHODS`) on ``target`` (:data:`TARGETS`) with the options of
    ``source`` (:data:`SOURCES`); its goal counts, metric and curve. With ``checkpoint_dir`` the run
    checkpoints there as it trains and a rerun resumes from it (removed once the run ends; a
    resumed run's ``wall_s`` and unknown-pair share count its last segment)."""
    import torch

    from agents.transfer import TransferConfig, make_options, run_method
    from sim.seeding import seed_everything

    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {METHODS}")
    if source not in SOURCES or (source != "stack2" and grid is not None):
        raise ValueError(f"unknown source {source!r}; expected one of {SOURCES} (all but stack2 in the pixel world)")
    torch.set_num_threads(1)
    seed_everything(seed)
    env = make_env(grid, resolution, pucks, target)
    explore = max(1, steps // 2) if exploration_steps is None else min(exploration_steps, steps)
    kind = "block" if method == "block_options" else "state"
    config = TransferConfig.thesis(grid is not None, steps, exploration_steps=explore,
                                   beta_anneal_steps=steps if beta_anneal_steps is None else beta_anneal_steps,
                                   stop_at_threshold=stop_at_threshold, option_kind=kind)
    t0 = time.perf_counter()
    options: list[Any] = []
    oracle: StateActionClassifier | None = None
    about: dict[str, Any] = {"source": source, "target": target}
    if method != "dqn":
        quotient = stacking_quotient()
        if grid is not None:
            oracle = GridOracle(grid)
        elif source == "stack2":
            oracle = RuleOracle(int(env.action_space.n))
        else:
            key = (source, target, resolution, pucks, reference_states)
            if key not in _REFERENCES:
                probe = make_env(grid, resolution, pucks, target)
                _REFERENCES[key] = reference_source(source, probe, resolution, pucks, states=reference_states)
                probe.close()
            reference = _REFERENCES[key]
            quotient = reference.quotient
            oracle = ReferenceOracle(int(env.action_space.n), reference)
            about |= {"reference_descriptors": reference.num_descriptors, "reference_blocks": reference.num_blocks,
                      "reference_states": int(reference.minimization.num_state_blocks)}
        if isinstance(oracle, RuleOracle):
            env = Labelled(env, oracle)
        gate = UNKNOWN_GATE if isinstance(oracle, ReferenceOracle) else 0.0
        options = make_options(quotient, kind=kind, confidence_threshold=gate)
        about |= {"num_options": len(options), "confidence_threshold": gate}
    checkpoint = None
    if checkpoint_dir is not None:
        checkpoint_dir.mkdir(parents=True, exist_ok=True)
        checkpoint = checkpoint_dir / f"{method}_{source}_{target}_{grid or resolution}_s{seed}.ckpt"
    res = run_method("dqn" if method == "dqn" else "options", env, config, seed=seed, options=options,
                     classifier=oracle, on_step=on_step if options else None, checkpoint_path=checkpoint)
    env.close()
    if checkpoint is not None:
        checkpoint.unlink(missing_ok=True)
    s = np.asarray(res["curve"]["successes"], dtype=bool)
    extra = {k: res[k] for k in ("option_values", "option_reached", "option_steps", "option_usage") if k in res}
    if isinstance(oracle, ReferenceOracle):
        about["unknown_action_share"] = oracle.unknown_actions / max(1, oracle.labelled_actions)
    return {"method": method, "seed": seed, **about, "goals": int(s.sum()), "episodes": int(len(s)),
            "last50": float(s[-50:].mean()) if len(s) else 0.0, "first_80": res["steps_to_threshold"],
            "wall_s": time.perf_counter() - t0, "curve": res["curve"], **extra}


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--grid", type=int, default=4, help="C of the C x C grid (default 4)")
    p.add_argument("--resolution", type=int, default=None,
                   help="run in the pixel world at R x R pixels instead of the grid (e.g. 56 or 112)")
    p.add_argument("--pucks", type=int, default=3, help="pucks in the target (default 3)")
    p.add_argument("--target", default="stack", choices=TARGETS,
                   help="the target task (default stack; stairs and component in the pixel world only)")
    p.add_argument("--steps", type=int, default=1500, help="env steps per run (default 1500)")
    p.add_argument("--exploration-steps", type=int, default=None,
                   help="steps over which epsilon falls to 0.1 (default: half the run)")
    p.add_argument("--beta-anneal-steps", type=int, default=None,
                   help="steps over which replay beta rises to 1 (default: the run; Table 4.1's protocol: 400000)")
    p.add_argument("--methods", default="options,dqn", help=f"comma list of {', '.join(METHODS)} (default options,dqn)")
    p.add_argument("--source", default="stack2", choices=SOURCES,
                   help="the options' source: stack2, the exact 2-puck stacking quotient (default), or the "
                        "exact partition of a 3-puck task (stack, component, stairs; pixel world only)")
    p.add_argument("--reference-states", type=int, default=400,
                   help="with a 3-puck source: states of the source's and of the target's episodes each that "
                        "its exact partition is made over (default 400)")
    p.add_argument("--checkpoint-dir", type=Path, default=None,
                   help="checkpoint each run here as it trains; a rerun of the same command resumes it")
    p.add_argument("--seeds", type=int, default=1, help="runs per method (default 1)")
    p.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--stop-at-threshold", action="store_true",
                   help="end a run at its first 80%% window (Table 4.1's metric) instead of going the whole budget")
    p.add_argument("--out", type=Path, default=None, help="write the runs as JSON here (after each run)")
    p.add_argument("--rerun", type=Path, default=None, help="record the options runs' first episodes to this .rrd")
    p.add_argument("--rerun-episodes", type=int, default=3, help="episodes of each options run to record (default 3)")
    a = p.parse_args(argv)
    methods = tuple(m.strip() for m in a.methods.split(",") if m.strip())
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        p.error(f"unknown method {bad[0] if bad else '(none)'!r}; expected some of {', '.join(METHODS)}")
    grid = None if a.resolution is not None else a.grid
    if (grid is not None and grid < 2) or (a.resolution is not None and a.resolution < 8) or a.pucks < 2 \
            or a.steps < 1 or a.seeds < 1 or (a.beta_anneal_steps is not None and a.beta_anneal_steps < 1):
        p.error(f"need grid >= 2 or resolution >= 8, pucks >= 2, steps >= 1, seeds >= 1, beta_anneal_steps >= 1; got grid={a.grid}, "
                f"resolution={a.resolution}, pucks={a.pucks}, steps={a.steps}, seeds={a.seeds}, "
                f"beta_anneal_steps={a.beta_anneal_steps}")
    if a.source != "stack2" and grid is not None:
        p.error(f"--source {a.source} needs the pixel world (--resolution R)")
    if a.target != "stack" and grid is not None:
        p.error(f"--target {a.target} needs the pixel world (--resolution R)")
    if a.reference_states < 1:
        p.error(f"--reference-states must be >= 1, got {a.reference_states}")
    recorder = None
    if a.rerun is not None:
        from experiments.rerun_log import OptionEpisodeRecorder

        recorder = OptionEpisodeRecorder(a.rerun, set(range(a.rerun_episodes)), num_blocks=4 if a.source == "stack2" else None)
    out: list[dict[str, Any]] = []
    try:
        for seed in range(a.seed, a.seed + a.seeds):
            for method in methods:
                r = run(method, grid, a.pucks, a.steps, seed, resolution=a.resolution or 56,
                        exploration_steps=a.exploration_steps, beta_anneal_steps=a.beta_anneal_steps,
                        stop_at_threshold=a.stop_at_threshold, source=a.source, target=a.target,
                        reference_states=a.reference_states, checkpoint_dir=a.checkpoint_dir,
                        on_step=recorder if method != "dqn" and seed == a.seed else None)
                out.append(r)
                print(f"{method:14s} seed {seed}: {r['goals']} goals in {r['episodes']} episodes, last 50 "
                      f"{r['last50']:.0%}, first 80% at {r['first_80']}, {r['wall_s']:.0f} s", flush=True)
                for u in r.get("option_usage", []):
                    if u["episodes"]:
                        print(f"    {str(u['choice']):9s}: chosen in {u['episodes']} episodes, reached its target in "
                              f"{u['reached']:.0%}, {u['mean_steps']:.1f} steps, {u['goals']} goal episodes", flush=True)
                if a.out is not None:
                    world = {"grid": grid} if grid is not None else {"resolution": a.resolution}
                    summary = {"command": vars(a) | {"out": str(a.out), "rerun": str(a.rerun),
                                                     "checkpoint_dir": str(a.checkpoint_dir)}, **world, "runs": out}
                    atomic_write_bytes(a.out, json.dumps(summary, indent=1).encode())
    finally:
        if recorder is not None:
            recorder.close()
    return out


if __name__ == "__main__":
    main()
