"""Why OPI stops splitting where it does: one Figure 4.5 cell re-run and traced against the world.

A Figure 4.5 campaign keeps each cell's record, not its partition, and its datasets hold height
maps, not world states, so a cell that converged too early (stairs: 3 blocks / 3 abstract states
where the task needs more) cannot be read from the campaign's files. This probe

1. re-collects the cell's (task, seed) dataset with the campaign's own collection, recording the
   world state before and after every step, and checks that it is the committed dataset (the
   same actions, rewards, terminals and observations, step by step: collection is seeded);
2. labels each transition with the world's descriptors of its state and next state
   (hand, stack heights, which stack bases are neighbours: :func:`experiments.exact_reference.descriptor`,
   the facts every task's goal is decided by);
3. projects the next states with the committed reward fit (OPI's first projection), then runs OPI
   from that fit with the cell's thresholds, as the campaign's cell does;
4. reports, for the first projection and the final partition: what world transitions each
   state-action block holds, which abstract state each kind of next state projects to, the
   (block, next abstract state) groups the split test (T_a) sees, and, per kind of next state,
   how confident g is of each block at its most confident pixel.

Run with the campaign's own flags after ``--`` (they choose the dataset, reward fit and g):
``MUJOCO_GL=egl .venv/bin/python -m benchmarks.opi_trace --task stairs --seed 100 --cell 100 0.5
--json benchmarks/results/opi_trace/stairs_s100_100_0.5.json -- --classifier drn_context --augment d4
--train-steps 1500 --warm-steps 500 --selection-seed 100 --size-thresholds 100 200
--confidence-thresholds 0.5 0.9 --out benchmarks/results/figure_4_5_context`` (one core, about
ten minutes at 56 px: the collection and one OPI refit per iteration; no evaluation episodes).
"""

from __future__ import annotations

import argparse
import pickle
import time
from collections import Counter
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from sim.errors import PucksError

TOP = 8
"""Kinds listed per block / abstract state / next-state kind (the most frequent first)."""


class TraceError(PucksError, ValueError):
    """The trace cannot be made: bad arguments, or a re-collection that is not the committed dataset."""


class WorldStateRecorder(gymnasium.Wrapper):
    """Keeps the world state and observation before and after every step (``steps``: one
    ``(state, next_state, obs, next_obs)`` per step, in order). It draws no random numbers, so a
    seeded run through it is the run without it."""

    def __init__(self, env: gymnasium.Env) -> None:
        super().__init__(env)
        self.steps: list[tuple[Any, Any, dict[str, Any], dict[str, Any]]] = []
        self._state: Any = None
        self._obs: dict[str, Any] | None = None

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._state, self._obs = self.env.unwrapped.state.copy(), obs
        return obs, info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        state = self.env.unwrapped.state.copy()
        self.steps.append((self._state, state, self._obs, obs))
        self._state, self._obs = state, obs
        return obs, reward, terminated, truncated, info


def recollect(config: Any, task: str, seed: int) -> list[tuple[Any, Any, dict, dict]]:
    """The steps of the campaign's collection of (task, seed), recorded by a :class:`WorldStateRecorder`."""
    from abstraction.compute import set_threads
    from experiments.pipeline import collect

    set_threads(config.threads)
    env = WorldStateRecorder(config.task_spec(task).make())
    collect(env, config.collect_config(), seed=seed)
    env.close()
    return env.steps


def align(data: Any, steps: list[tuple[Any, Any, dict, dict]]) -> list[tuple[Any, Any]]:
    """The (state, next state) world states of each of ``data``'s transitions; raises
    :class:`TraceError` unless the recorded run is ``data`` step for step (the dataset keeps the
    run's newest transitions, in order)."""
    from sim.heights import to_millimetres

    n = len(data)
    if len(steps) < n:
        raise TraceError(f"the re-collection made {len(steps)} steps, fewer than the dataset's {n} transitions")
    steps = steps[len(steps) - n:]
    for i, (state, nxt, obs, next_obs) in enumerate(steps):
        for name, got, want in (("holding", obs["holding"], data.states["holding"][i]),
                                ("next holding", next_obs["holding"], data.next_states["holding"][i])):
            if int(got) != int(want):
                raise TraceError(f"transition {i}: the re-collection's {name} is {int(got)}, the dataset's "
                                 f"{int(want)}; the dataset was not made by this collection")
        for name, got, want in (("height map", obs["heightmap"], data.states["heightmap"][i]),
                                ("next height map", next_obs["heightmap"], data.next_states["heightmap"][i])):
            want = np.asarray(want)
            if not np.array_equal(to_millimetres(np.asarray(got), want.dtype), want):  # as the replay stores it
                raise TraceError(f"transition {i}: the re-collection's {name} differs from the dataset's; "
                                 f"the dataset was not made by this collection")
    return [(s, t) for s, t, _, _ in steps]


def block_contents(labels: np.ndarray, kinds: list[str], top: int = TOP) -> list[dict[str, Any]]:
    """Per block: its size and its most frequent transition kinds."""
    out = []
    for k in range(int(labels.max()) + 1 if len(labels) else 0):
        idx = np.flatnonzero(labels == k)
        out.append({"block": k, "size": int(len(idx)),
                    "kinds": Counter(kinds[i] for i in idx).most_common(top)})
    return out


def projection_table(state_blocks: np.ndarray, membership: np.ndarray, terminal: np.ndarray,
                     next_kinds: list[str], top: int = TOP) -> dict[str, Any]:
    """Per abstract state (a projection's state block): its block set and the kinds of next
    states that project to it; per kind of next state: the abstract states it projects to
    (``-1``: unreliable, not counted toward T_a)."""
    states = []
    for c in range(len(membership)):
        idx = np.flatnonzero(state_blocks == c)
        states.append({"state": c, "blocks": np.flatnonzero(membership[c]).tolist(),
                       "terminal": bool(terminal[c]), "next_states": int(len(idx)),
                       "kinds": Counter(next_kinds[i] for i in idx).most_common(top)})
    by_kind: dict[str, Counter] = {}
    for kind, c in zip(next_kinds, state_blocks.tolist()):
        by_kind.setdefault(kind, Counter())[c] += 1
    kinds = sorted(by_kind, key=lambda k: -sum(by_kind[k].values()))
    return {"states": states, "unreliable": int((state_blocks < 0).sum()),
            "next_state_kinds": [{"kind": k, "count": int(sum(by_kind[k].values())),
                                  "projected_to": sorted(by_kind[k].items())} for k in kinds]}


def split_groups(labels: np.ndarray, state_blocks: np.ndarray, size_threshold: int,
                 counted: np.ndarray | None = None) -> list[dict[str, Any]]:
    """The (block b, next abstract state c) groups the split test sees: their sizes (counted
    transitions under the original rules) against T_a; the rest of b is everything outside c."""
    weight = np.ones(len(labels), bool) if counted is None else np.asarray(counted, bool)
    known = state_blocks >= 0
    out = []
    for b in range(int(labels.max()) + 1 if len(labels) else 0):
        in_b = known & (labels == b)
        total = int((in_b & weight).sum())
        for c in np.unique(state_blocks[in_b]).tolist():
            n = int((in_b & (state_blocks == c) & weight).sum())
            out.append({"block": b, "next_state": int(c), "count": n, "rest": total - n,
                        "both_above_T_a": n > size_threshold and total - n > size_threshold})
    return out


def sample_by_kind(next_kinds: list[str], eligible: np.ndarray, *, per_kind: int, kinds: int,
                   rng: np.random.Generator) -> list[tuple[str, np.ndarray, int]]:
    """The ``kinds`` most frequent kinds among the ``eligible`` next states: ``(kind, up to
    per_kind of its indices drawn without replacement and sorted, how many it has)``."""
    pool: dict[str, list[int]] = {}
    for i, kind in enumerate(next_kinds):
        if eligible[i]:
            pool.setdefault(kind, []).append(i)
    return [(kind, np.sort(rng.choice(pool[kind], min(per_kind, len(pool[kind])), replace=False)), len(pool[kind]))
            for kind in sorted(pool, key=lambda k: -len(pool[k]))[:kinds]]


def block_confidence(classifier: Any, next_states: dict[str, np.ndarray], next_kinds: list[str],
                     terminal: np.ndarray, *, per_kind: int, kinds: int, seed: int) -> list[dict[str, Any]]:
    """For the ``kinds`` most frequent kinds of non-terminal next state: over up to ``per_kind``
    of them, the mean and the quartiles of each block's probability at its most confident pixel."""
    out = []
    for kind, idx, of in sample_by_kind(next_kinds, ~terminal, per_kind=per_kind, kinds=kinds,
                                        rng=np.random.default_rng(seed)):
        proba = classifier.predict_proba({k: np.asarray(v)[idx] for k, v in next_states.items()})
        best = proba.max(axis=1)  # (n, K): each block's most confident pixel
        q1, q2, q3 = np.quantile(best, [0.25, 0.5, 0.75], axis=0)
        out.append({"kind": kind, "states": int(len(idx)), "of": of,
                    "max_proba_mean": best.mean(axis=0).round(3).tolist(),
                    "max_proba_quartiles": [[round(float(a), 3), round(float(b), 3), round(float(c), 3)]
                                            for a, b, c in zip(q1, q2, q3)]})
    return out


def final_goal_block(labels: np.ndarray, terminal: np.ndarray) -> int:
    """The block most of the goal-reaching (terminal) transitions are in."""
    if not terminal.any():
        raise TraceError("the dataset has no goal-reaching transition, so it has no goal block to trace")
    return int(np.bincount(labels[terminal]).argmax())


def goal_pixels(classifier: Any, data: Any, worlds: list[tuple[Any, Any]], next_kinds: list[str], env: Any, *,
                goal_block: int, confidence_threshold: float, per_kind: int, kinds: int,
                seed: int) -> list[dict[str, Any]]:
    """Where g puts the goal block, checked against the world rules: for the ``kinds`` most
    frequent kinds of non-terminal next state with the hand full (where a placement can reach the
    goal), over up to ``per_kind`` of them, the pixels g assigns to ``goal_block`` with probability
    >= T_c, each resolved by the rules: how many reach the goal, what the others do instead, and
    in how many states g shows the goal block where no action reaches the goal (the states a T_c
    cannot tell from goal-able ones)."""
    from experiments.exact_reference import describe, descriptor
    from sim import rules

    u = env.unwrapped
    holding = np.asarray(data.next_states["holding"]) == 1
    eligible = holding & ~np.asarray(data.dones, bool)
    out = []
    for kind, idx, _ in sample_by_kind(next_kinds, eligible, per_kind=per_kind, kinds=kinds,
                                       rng=np.random.default_rng(seed)):
        proba = classifier.predict_proba({k: np.asarray(v)[idx] for k, v in data.next_states.items()})
        flagged = (proba.argmax(axis=-1) == goal_block) & (proba.max(axis=-1) >= confidence_threshold)
        outcomes: Counter = Counter()
        shown, goal_able, shown_not_goal_able, true_pixels = 0, 0, 0, 0
        for row, i in enumerate(idx.tolist()):
            state = worlds[i][1]
            reaches = [rules.apply(state, u.workspace, *xy)[0] for xy in u._action_xy]
            is_goal = np.fromiter((u.task.is_goal(new) for new in reaches), bool, count=len(reaches))
            goal_able += bool(is_goal.any())
            if flagged[row].any():
                shown += 1
                shown_not_goal_able += not is_goal.any()
            for a in np.flatnonzero(flagged[row]).tolist():
                if is_goal[a]:
                    true_pixels += 1
                    outcomes["goal"] += 1
                else:
                    new = reaches[a]
                    outcomes["no-op" if new is state else describe(descriptor(new))] += 1
        out.append({"kind": kind, "states": int(len(idx)), "goal_able_states": goal_able,
                    "states_showing_goal_block": shown, "showing_it_without_a_goal_action": shown_not_goal_able,
                    "goal_block_pixels": int(flagged.sum()), "of_which_reach_the_goal": true_pixels,
                    "outcomes": outcomes.most_common(TOP)})
    return out


def trace(config: Any, task: str, seed: int, size_threshold: int, confidence_threshold: float,
          min_block_area: int, *, out: Path, per_kind: int = 50, confidence_kinds: int = 10) -> dict[str, Any]:
    """The trace of one cell of the campaign ``config`` whose folder is ``out`` (see the module
    docstring)."""
    from abstraction.opi import OPIConfig, online_partition_iteration, project, split_rewards
    from abstraction.transitions import Transitions
    from experiments.exact_reference import describe, descriptor
    from experiments.figure_4_5 import dataset_stem, reward_fit_path
    from sim.seeding import seed_everything

    dataset = dataset_stem(out, config, task, seed).with_suffix(".npz")
    fit_path = reward_fit_path(out, config, task, seed)
    for path in (dataset, fit_path):
        if not path.exists():
            raise TraceError(f"{path} does not exist: run the campaign's (task, seed) = ({task!r}, {seed}) first, "
                             f"with these flags and --out {out}")
    data = Transitions.load(dataset)
    t0, cpu0 = time.perf_counter(), time.process_time()
    worlds = align(data, recollect(config, task, seed))
    collect_s = time.process_time() - cpu0
    kinds_s = [describe(descriptor(s)) for s, _ in worlds]
    kinds_t = [describe(descriptor(t)) for _, t in worlds]
    pair_kinds = [f"{a}  ->  {b}" for a, b in zip(kinds_s, kinds_t)]
    terminal = np.asarray(data.dones, bool)
    opi = OPIConfig(size_threshold=size_threshold, confidence_threshold=confidence_threshold,
                    max_blocks=config.max_blocks, max_iterations=config.max_iterations,
                    min_block_area=min_block_area, confidence_rule=config.confidence_rule, seed=seed,
                    merge_confused=config.merge_confused)
    classifier = pickle.loads(fit_path.read_bytes())
    first = project(classifier, data.next_states, terminal, confidence_threshold=confidence_threshold,
                    min_block_area=min_block_area, confidence_rule=config.confidence_rule)
    reward_labels, _ = split_rewards(data.rewards)
    goal_block = final_goal_block(reward_labels, terminal)
    env = config.task_spec(task).make()
    report: dict[str, Any] = {
        "task": task, "seed": seed, "size_threshold": size_threshold, "confidence_threshold": confidence_threshold,
        "min_block_area": min_block_area, "confidence_rule": config.confidence_rule,
        **({"merge_confused": True} if config.merge_confused else {}),
        "dataset": str(dataset), "reward_fit": str(fit_path), "num_transitions": len(data),
        "recollection_matches_dataset": True, "recollect_core_s": round(collect_s, 1),
        "transition_kinds": Counter(pair_kinds).most_common(3 * TOP),
        "reward_partition": {
            "blocks": block_contents(reward_labels, pair_kinds),
            "projection": projection_table(first.state_blocks, first.membership, first.terminal, kinds_t),
            "split_groups": split_groups(reward_labels, first.state_blocks, size_threshold, first.confident),
            "block_confidence": block_confidence(classifier, data.next_states, kinds_t, terminal,
                                                 per_kind=per_kind, kinds=confidence_kinds, seed=seed),
            "goal_pixels": goal_pixels(classifier, data, worlds, kinds_t, env, goal_block=goal_block,
                                       confidence_threshold=confidence_threshold, per_kind=per_kind,
                                       kinds=confidence_kinds, seed=seed)},
    }
    seed_everything(seed)
    cpu1 = time.process_time()
    result = online_partition_iteration(data, classifier, opi, fitted_on_rewards=True)
    report["opi"] = {"iterations": result.iterations, "stop_reason": result.stop_reason, "merges": result.merges,
                     "num_sa_blocks": result.num_sa_blocks, "num_state_blocks": result.num_state_blocks,
                     "core_s": round(time.process_time() - cpu1, 1)}
    report["final_partition"] = {
        "blocks": block_contents(result.sa_labels, pair_kinds),
        "projection": projection_table(result.next_state_blocks, result.membership, result.terminal, kinds_t),
        "split_groups": split_groups(result.sa_labels, result.next_state_blocks, size_threshold,
                                     result.next_state_confident),
        "block_confidence": block_confidence(result.classifier, data.next_states, kinds_t, terminal,
                                             per_kind=per_kind, kinds=confidence_kinds, seed=seed),
        "goal_pixels": goal_pixels(result.classifier, data, worlds, kinds_t, env,
                                   goal_block=final_goal_block(result.sa_labels, terminal),
                                   confidence_threshold=confidence_threshold, per_kind=per_kind,
                                   kinds=confidence_kinds, seed=seed)}
    env.close()
    report["wall_s"] = round(time.perf_counter() - t0, 1)
    return report


def summary_lines(report: dict[str, Any]) -> list[str]:
    """The trace as text: per stage, the blocks, the abstract states and the split groups."""
    lines = [f"{report['task']} seed {report['seed']}, T_a {report['size_threshold']}, T_c "
             f"{report['confidence_threshold']}: OPI {report['opi']['num_sa_blocks']} blocks / "
             f"{report['opi']['num_state_blocks']} states after {report['opi']['iterations']} iterations "
             f"({report['opi']['stop_reason']})"]
    for stage in ("reward_partition", "final_partition"):
        part = report[stage]
        lines.append(f"== {stage}")
        for b in part["blocks"]:
            lines.append(f"  block {b['block']} ({b['size']}): " + "; ".join(f"{k} x{n}" for k, n in b["kinds"][:4]))
        for s in part["projection"]["states"]:
            lines.append(f"  state {s['state']} blocks {s['blocks']}{' terminal' if s['terminal'] else ''} "
                         f"({s['next_states']}): " + "; ".join(f"{k} x{n}" for k, n in s["kinds"][:4]))
        lines.append(f"  unreliable next states: {part['projection']['unreliable']}")
        for g in part["split_groups"]:
            lines.append(f"  split test: block {g['block']} -> state {g['next_state']}: {g['count']} vs rest "
                         f"{g['rest']}{'  (both > T_a)' if g['both_above_T_a'] else ''}")
        for c in part["block_confidence"]:
            lines.append(f"  P(block) at its best pixel, {c['kind']} ({c['states']}): "
                         + ", ".join(f"{p:.2f}" for p in c["max_proba_mean"]))
        for g in part["goal_pixels"]:
            lines.append(f"  goal block >= T_c, {g['kind']}: shown in {g['states_showing_goal_block']} of "
                         f"{g['states']} states ({g['showing_it_without_a_goal_action']} without a goal action; "
                         f"{g['goal_able_states']} goal-able); {g['goal_block_pixels']} pixels, "
                         f"{g['of_which_reach_the_goal']} reach it; "
                         + "; ".join(f"{k} x{n}" for k, n in g["outcomes"][:4]))
    return lines


def main(argv: list[str] | None = None) -> dict[str, Any]:
    from experiments.report.figure_4_5 import EXPERIMENT
    from scripts._cli import campaign_cli
    from experiments.results import write_json

    import sys

    argv = list(sys.argv[1:] if argv is None else argv)
    ours, campaign = (argv[: argv.index("--")], argv[argv.index("--") + 1:]) if "--" in argv else (argv, [])
    p = argparse.ArgumentParser(prog="python -m benchmarks.opi_trace", description=__doc__.split("\n\n")[0],
                                epilog="after --: the Figure 4.5 campaign's own flags (its --out included)")
    p.add_argument("--task", required=True, help="the cell's task (as the campaign names it)")
    p.add_argument("--seed", type=int, required=True, help="the cell's seed")
    p.add_argument("--cell", nargs=2, type=float, required=True, metavar=("T_A", "T_C"),
                   help="the cell's size threshold T_a and confidence threshold T_c")
    p.add_argument("--min-block-area", type=int, default=1, help="the cell's projection (default 1)")
    p.add_argument("--per-kind", type=int, default=50, help="next states per kind scored for block confidence")
    p.add_argument("--json", type=Path, default=None, help="write the trace here (default: print only)")
    args = p.parse_args(ours)
    if args.cell[0] != int(args.cell[0]) or args.cell[0] < 0:
        raise TraceError(f"T_a must be an integer >= 0, got {args.cell[0]!r}")
    req = campaign_cli(EXPERIMENT.config, campaign, prog="benchmarks.opi_trace --",
                       description=EXPERIMENT.description, out_default=EXPERIMENT.out_default,
                       presets=dict(EXPERIMENT.presets), output_name=EXPERIMENT.output_name,
                       legacy_flags=dict(EXPERIMENT.legacy_flags))
    if args.task not in req.config.tasks:
        raise TraceError(f"task {args.task!r} is not one of the campaign's tasks {req.config.tasks}")
    report = trace(req.config, args.task, args.seed, int(args.cell[0]), float(args.cell[1]), args.min_block_area,
                   out=req.out, per_kind=args.per_kind)
    report["command"] = "python -m benchmarks.opi_trace " + " ".join(argv)
    for line in summary_lines(report):
        print(line)
    if args.json is not None:
        write_json(args.json, report)
    return report


if __name__ == "__main__":
    from scripts._cli import cli_errors

    with cli_errors():  # a bad argument or a dataset this collection did not make: one line, exit 2
        main()
