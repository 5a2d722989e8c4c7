"""What each option of a source partition does in a target world, read off the world itself.

An options trial of Table 4.1 records, per episode, whether the chosen option *reached* its
abstract state; that is g's judgement (the next state projected through g). This probe runs every
option alone (no DQN, no learning) from fresh starts of the target task and tallies what the
world says after it: the heights of its stacks, whether the hand holds a puck, whether the
target's goal was reached, next to g's verdict. An option g says reached but the world says did
not is g misreading scenes unlike its source's (issue 18, item 0).

The options come from a cached campaign partition (``--partition``, a pickle holding
``quotient`` and ``classifier``: the files under ``OUT/sources/`` of ``scripts.reproduce
table-4-1``), or with ``--oracle`` from the exact 2-puck stacking quotient acting through the rule
oracle of :mod:`benchmarks.options_vs_dqn` (the yardstick: every option should do what it says).

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.option_outcomes --partition
benchmarks/results/table_4_1/sources/stack2_t0_2cc317864610.pkl --task stack --pucks 3
--resolution 112 --episodes 20`` (about 10 s on one core).
"""

from __future__ import annotations

import argparse
import collections
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from sim.atomic import atomic_write_bytes


def world_outcome(state: Any) -> dict[str, Any]:
    """The world's own description of ``state``: its stacks' heights (tallest first, single pucks
    included) and whether the hand holds a puck."""
    return {"stack_heights": sorted((len(s) for s in state.stacks()), reverse=True),
            "holding": int(state.holding)}


def option_outcomes(env: Any, options: list[Any], classifier: Any, *, episodes: int, seed: int,
                    step_cap: int | None = None) -> list[dict[str, Any]]:
    """Run each of ``options`` alone from ``episodes`` starts of ``env`` (the same starts for
    every option), a state option for at most ``step_cap`` steps (None: the transfer runs' cap);
    one record per (option, episode): the option's steps, g's ``reached``, the target's
    ``success`` and :func:`world_outcome` after it."""
    from agents.transfer import TransferConfig, run_option
    from sim.seeding import episode_seed, make_rng

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes!r}")
    if step_cap is None:
        step_cap = TransferConfig().option_step_cap
    records = []
    for index, option in enumerate(options):
        rng = make_rng(seed + index)
        for episode in range(episodes):
            obs, _ = env.reset(seed=episode_seed(seed, episode))
            run = run_option(env, obs, option, classifier, None, rng, step_cap)
            records.append({"option": index, "target": int(option.target), "kind": option.kind,
                            "target_is_terminal": option.target_is_terminal, "episode": episode,
                            "steps": run.steps, "reached": bool(run.reached), "success": bool(run.success),
                            **world_outcome(env.unwrapped.state)})
    return records


def summarise(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per option: how often g said it reached its state, and each world outcome's count (with
    how many of those g called reached)."""
    out = []
    for index in sorted({r["option"] for r in records}):
        mine = [r for r in records if r["option"] == index]
        tally: collections.Counter = collections.Counter()
        reached: collections.Counter = collections.Counter()
        for r in mine:
            key = (tuple(r["stack_heights"]), r["holding"])
            tally[key] += 1
            reached[key] += r["reached"]
        out.append({"option": index, "target": mine[0]["target"], "kind": mine[0]["kind"],
                    "target_is_terminal": mine[0]["target_is_terminal"], "episodes": len(mine),
                    "reached": sum(r["reached"] for r in mine), "success": sum(r["success"] for r in mine),
                    "mean_steps": float(np.mean([r["steps"] for r in mine])),
                    "outcomes": [{"stack_heights": list(k[0]), "holding": k[1], "count": n, "reached": reached[k]}
                                 for k, n in tally.most_common()]})
    return out


def load_partition(path: Path) -> tuple[Any, Any]:
    """The quotient and g of a cached campaign partition (read as the campaign reads it)."""
    from experiments.campaign import Artifact

    partition = Artifact(Path(path)).load()
    if not isinstance(partition, dict) or not {"quotient", "classifier"} <= partition.keys():
        raise ValueError(f"{path} is not a campaign partition (a dict with 'quotient' and 'classifier')")
    return partition["quotient"], partition["classifier"]


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    p = argparse.ArgumentParser(prog="benchmarks.option_outcomes", description=__doc__.split("\n\n")[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--partition", type=Path, help="a cached campaign partition (pickle)")
    src.add_argument("--oracle", action="store_true", help="the exact 2-puck stacking quotient and the rule oracle")
    p.add_argument("--task", default="stack", help="target task kind (stack, two_stacks, component, stairs)")
    p.add_argument("--pucks", type=int, default=3, help="pucks in the target world")
    p.add_argument("--resolution", type=int, default=112, help="height-map side R [px] on the 0.448 m table")
    p.add_argument("--episodes", type=int, default=20, help="starts per option")
    p.add_argument("--option-kind", choices=("state", "block"), default="state",
                   help="state: one option per abstract state (the thesis's text); block: per block (the original's code)")
    p.add_argument("--confidence-threshold", type=float, default=0.9, help="T_c the options project with")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--out", type=Path, help="write the records and the summary here (JSON)")
    a = p.parse_args(argv)

    import envs  # noqa: F401  (registers the gymnasium ids)
    from abstraction.compute import set_threads
    from agents.transfer import make_options
    from envs.task_table import TaskSpec
    from sim.seeding import seed_everything

    set_threads(a.threads)
    seed_everything(a.seed)
    env = TaskSpec(a.task, num_pucks=a.pucks, resolution=a.resolution).make()
    if a.oracle:
        from benchmarks.options_vs_dqn import Labelled, RuleOracle, stacking_quotient

        classifier = RuleOracle(int(env.action_space.n))
        env, quotient, threshold = Labelled(env, classifier), stacking_quotient(), 0.0
    else:
        quotient, classifier = load_partition(a.partition)
        threshold = a.confidence_threshold
    options = make_options(quotient, confidence_threshold=threshold, kind=a.option_kind)
    t0 = time.perf_counter()
    records = option_outcomes(env, options, classifier, episodes=a.episodes, seed=a.seed)
    env.close()
    summary = summarise(records)
    for s in summary:
        shown = ", ".join(f"{o['count']}x stacks {o['stack_heights']} holding {o['holding']} (g: reached {o['reached']})"
                          for o in s["outcomes"])
        print(f"option {s['option']} ({s['kind']} {s['target']}{', the source goal' if s['target_is_terminal'] else ''}): "
              f"g says reached {s['reached']}/{s['episodes']}, {s['mean_steps']:.2f} steps; world: {shown}")
    print(f"{len(records)} option runs in {time.perf_counter() - t0:.0f} s")
    if a.out is not None:
        doc = {"config": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(a).items()},
               "summary": summary, "records": records}
        atomic_write_bytes(a.out, (json.dumps(doc, indent=1) + "\n").encode())
    return summary


if __name__ == "__main__":
    main()
