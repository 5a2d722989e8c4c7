"""Library side of the Figure 4.5 grid search: configuration, jobs, the results file, summary, plot.

A sweep is a set of *cells* ``(task, seed, T_a, T_c)``. Per ``(task, seed)`` three things run
once and are cached under ``OUT/datasets/`` (keyed by a fingerprint of their settings):

1. the *dataset* (Algorithm 2): the newest ``num_transitions`` transitions of an FC-DQN with the
   thesis preset trained ``collect_steps`` steps on the task, a declared ``scripted_fraction`` of
   its episodes played by the scripted solver (``<task>_s<seed>_<hash>.npz``);
2. g's *reward fit*: OPI's first fit of the DRN on the reward partition, which no threshold
   affects (``..._g0.pkl``); every cell continues from a copy, with the same result as fitting
   it itself;
3. the *references*: a random policy (floor) and the scripted solver (ceiling) on the very
   episodes the cells' quotient policies are evaluated on (one line in ``OUT/references.jsonl``).

Every cell is then a *partition job*: OPI with size threshold ``T_a`` and confidence threshold
``T_c`` and the quotient policy's mean reward per episode (max 10).

Jobs run on a local :class:`~concurrent.futures.ProcessPoolExecutor` (``spawn``), inline
(``workers=0``), or on a Ray cluster (``ray_address``; ray is imported only then). Only the
driver writes: each finished cell is appended as one JSON line to ``OUT/cells.jsonl`` (with a
fingerprint of the settings that determine its value), so a rerun with the same ``OUT`` skips
the finished cells; a run with other settings refuses the file instead of mixing results.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from envs.pucks import DEFAULT_WORKSPACE_SIZE
from envs.task_table import TaskSpec
from experiments.jobs import CampaignConfig, fingerprint, jsonable, make_runner, read_results
from experiments.pipeline import PipelineError
from experiments.results import append_jsonl, write_json

RESULTS_FILE = "cells.jsonl"
"""Name of the append-only per-cell results file inside ``OUT``."""
REFERENCES_FILE = "references.jsonl"
"""Name of the append-only per-(task, seed) reference-policy file inside ``OUT``."""


class SweepError(PipelineError):
    """Bad sweep configuration or an incompatible results file (message names the value)."""


# ---------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class SweepConfig(CampaignConfig):
    """Everything that defines a grid search (defaults: the reported reduced scale)."""

    tasks: tuple[str, ...] = ("stack", "component", "stairs")
    """Task aliases or env ids (thesis Figure 4.4: stack, component, stairs)."""
    size_thresholds: tuple[int, ...] = (10, 50)
    """OPI state-action block size thresholds T_a (>= 0; thesis grid 10, 50, 100, 200)."""
    confidence_thresholds: tuple[float, ...] = (0.0, 0.9)
    """OPI prediction confidence thresholds T_c (in [0, 1]; thesis grid 0, 0.5, 0.9)."""
    min_block_areas: tuple[int, ...] = (1,)
    """Projections: 1 is the thesis's; n > 1 the robust projection that ignores blocks a state
    predicts on fewer than n actions (pixels), in OPI and in the quotient policy."""
    seeds: int = 5
    """Seeds per cell (thesis: 20); seed i of the run is ``base_seed + i``."""
    base_seed: int = 0
    """First seed."""
    num_pucks: int | None = None
    """Pucks per task (None: the task's default, 3)."""
    resolution: int = 56
    """Height-map side R in pixels (thesis 112; the 0.448 m table keeps its size: 8 mm a pixel at 56)."""
    collect_steps: int = 10_000
    """Env steps of the collecting DQN per (task, seed) (thesis 3 pucks: 800k)."""
    num_transitions: int = 10_000
    """Newest transitions kept as the dataset (thesis: 20k)."""
    scripted_fraction: float = 0.5
    """Fraction of collection episodes played by the scripted solver (their steps train the DQN
    too); 0 is the thesis's pure DQN experience."""
    max_blocks: int = 10
    """OPI limit on state-action blocks (thesis pucks: 10)."""
    max_iterations: int = 20
    """OPI iteration limit, generous enough that convergence or max_blocks stops a run."""
    train_steps: int = 300
    """DRN optimiser steps per OPI iteration on the thesis schedule (thesis: 1500; lr 0.1 divided by
    10 at one third and two thirds, batch 64, weight decay 1e-4, balancing, calibration)."""
    train_batch: int = 64
    """Classifier mini-batch size (thesis: 64)."""
    eval_episodes: int = 50
    """Evaluation episodes per cell and per reference policy (thesis: 50)."""

    def __post_init__(self) -> None:
        if not self.tasks:
            raise SweepError("no tasks given")
        for t in self.tasks:
            TaskSpec(t)  # raises UnknownTaskError naming t
        if not self.size_thresholds or not self.confidence_thresholds:
            raise SweepError("the grid needs at least one size threshold and one confidence threshold")
        for ta in self.size_thresholds:
            if int(ta) != ta or ta < 0:
                raise SweepError(f"size threshold T_a must be an integer >= 0, got {ta!r}")
        for tc in self.confidence_thresholds:
            if not 0.0 <= tc <= 1.0:
                raise SweepError(f"confidence threshold T_c must be in [0, 1], got {tc!r}")
        if not self.min_block_areas:
            raise SweepError("the grid needs at least one min_block_area (1: the thesis's projection)")
        for area in self.min_block_areas:
            if int(area) != area or area < 1:
                raise SweepError(f"min_block_area must be an integer >= 1, got {area!r}")
        for name in ("seeds", "collect_steps", "num_transitions", "max_blocks", "max_iterations",
                     "train_batch", "eval_episodes", "resolution"):
            if getattr(self, name) < 1:
                raise SweepError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if self.train_steps < 3:
            raise SweepError(f"train_steps must be >= 3 (the schedule divides it in thirds), got {self.train_steps!r}")
        if self.num_transitions > self.collect_steps:
            raise SweepError(f"num_transitions={self.num_transitions} exceeds collect_steps={self.collect_steps}")
        self.check_campaign(SweepError)
        if not 0.0 <= self.scripted_fraction <= 1.0:
            raise SweepError(f"scripted_fraction must be in [0, 1], got {self.scripted_fraction!r}")
        if self.resolution % 4:
            raise SweepError(f"resolution must be a multiple of 4 (the DRN downsamples by 4), got {self.resolution}")

    @classmethod
    def tiny(cls, **overrides: Any) -> SweepConfig:
        """Seconds-long settings for tests: 1 task, 1 seed, a 2 x 1 grid, tiny collection."""
        base = cls(tasks=("stack",), size_thresholds=(0, 5), confidence_thresholds=(0.0,), seeds=1,
                   num_pucks=2, resolution=32, collect_steps=80, num_transitions=80, max_iterations=3,
                   train_steps=6, train_batch=8, eval_episodes=4, workers=0)
        return dataclasses.replace(base, **overrides)

    @classmethod
    def full(cls, **overrides: Any) -> SweepConfig:
        """Thesis scale (112 px, 20 seeds, 800k DQN steps, 20k transitions, 1500 DRN steps, 50
        evaluation episodes, the whole T_a x T_c grid, no scripted episodes): a GPU cluster's job."""
        base = cls(size_thresholds=(10, 50, 100, 200), confidence_thresholds=(0.0, 0.5, 0.9), seeds=20,
                   resolution=112, collect_steps=800_000, num_transitions=20_000, scripted_fraction=0.0,
                   max_iterations=50, train_steps=1500, train_batch=64, eval_episodes=50)
        return dataclasses.replace(base, **overrides)

    # ---------------------------------------------------------------- derived
    def task_spec(self, task: str) -> TaskSpec:
        return TaskSpec(task, num_pucks=self.num_pucks, resolution=self.resolution)

    def seed_values(self) -> list[int]:
        return [self.base_seed + i for i in range(self.seeds)]

    def collect_config(self) -> Any:
        """The (task, seed) collection: the thesis DQN, epsilon over half the run."""
        from experiments.pipeline import CollectConfig

        return CollectConfig.thesis(False, self.collect_steps, num_transitions=self.num_transitions,
                                    scripted_fraction=self.scripted_fraction, device="cpu",
                                    precision=self.precision)

    def train_config(self) -> Any:
        """g's training per OPI iteration: the thesis DRN schedule at ``train_steps``."""
        from abstraction.classifiers.training import TrainConfig

        return TrainConfig.thesis_drn(self.train_steps, batch_size=self.train_batch, device="cpu",
                                      precision=self.precision)

    def collect_fingerprint(self, task: str) -> str:
        """Hash of what determines a (task, seed) dataset."""
        keys = {"task": self.task_spec(task).to_dict(), "collect": jsonable(self.collect_config()),
                "threads": self.threads, "collector": "thesis DQN v1"}
        return fingerprint(keys)

    def reward_fit_fingerprint(self, task: str) -> str:
        """Hash of what determines g's first fit on a (task, seed) dataset."""
        return fingerprint({"collect": self.collect_fingerprint(task), "train": jsonable(self.train_config())})

    def reference_fingerprint(self, task: str) -> str:
        """Hash of what determines the reference policies' scores for a (task, seed)."""
        return fingerprint({"task": self.task_spec(task).to_dict(), "eval_episodes": self.eval_episodes})

    def cell_fingerprint(self, task: str) -> str:
        """Hash of what determines a cell's value besides (seed, T_a, T_c)."""
        keys = {"reward_fit": self.reward_fit_fingerprint(task), "max_blocks": self.max_blocks,
                "max_iterations": self.max_iterations, "eval_episodes": self.eval_episodes}
        return fingerprint(keys)

    def scale(self) -> dict[str, Any]:
        """The scale a result was produced at (reported beside every number)."""
        workspace_m = DEFAULT_WORKSPACE_SIZE  # pixel envs keep the table at every resolution
        return {"resolution": self.resolution, "workspace_m": workspace_m,
                "pixel_m": workspace_m / self.resolution, "collect_steps": self.collect_steps,
                "transitions": self.num_transitions, "scripted_fraction": self.scripted_fraction,
                "drn_steps": self.train_steps, "drn_batch": self.train_batch, "seeds": self.seeds,
                "episodes": self.eval_episodes, "max_blocks": self.max_blocks,
                "max_iterations": self.max_iterations}

    def cells(self) -> list[CellKey]:
        """Every cell of the sweep, task-major."""
        return [CellKey(TaskSpec(t).env_id, t, s, int(ta), float(tc), int(area)) for t in self.tasks
                for s in self.seed_values() for area in self.min_block_areas for ta in self.size_thresholds
                for tc in self.confidence_thresholds]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)




@dataclass(frozen=True)
class CellKey:
    """One cell of the grid for one seed."""

    env_id: str
    """Resolved env id."""
    task: str
    """The task as given (alias or id)."""
    seed: int
    """Collection and partition seed."""
    size_threshold: int
    """T_a."""
    confidence_threshold: float
    """T_c."""
    min_block_area: int = 1
    """Projection: 1 the thesis's, n > 1 robust (see :class:`~abstraction.opi.OPIConfig`)."""

    def ident(self) -> tuple[str, int, int, float, int]:
        return (self.env_id, self.seed, self.size_threshold, self.confidence_threshold, self.min_block_area)


# ---------------------------------------------------------------------------------- jobs
def collect_job(config: SweepConfig, task: str, seed: int) -> tuple[Any, dict[str, Any]]:
    """Algorithm 2 for (task, seed): the thesis DQN (with the declared scripted share) trained on
    the task; returns its newest transitions and a summary of the run (no per-episode curve)."""
    from abstraction.compute import set_threads
    from experiments.pipeline import collect

    t0 = time.perf_counter()
    set_threads(config.threads)
    env = config.task_spec(task).make()
    res = collect(env, config.collect_config(), seed=seed)
    env.close()
    summary = {k: v for k, v in res.summary.items() if k != "curve"}
    return res.transitions, {**summary, "wall_s": time.perf_counter() - t0}


def prepare_job(config: SweepConfig, task: str, seed: int, data: Any) -> tuple[Any, dict[str, Any]]:
    """Work every cell of (task, seed) shares: g's fit on the reward partition (OPI's first fit,
    which no threshold affects) and the reference policies on the cells' evaluation episodes.
    Returns the fitted classifier and the references' row."""
    from abstraction.compute import set_threads
    from abstraction.opi import OPIConfig, fit_on_rewards
    from agents.reference import REFERENCE_POLICIES, evaluate_reference
    from experiments.pipeline import load_dataset, make_classifier
    from sim.seeding import seed_everything

    t0 = time.perf_counter()
    set_threads(config.threads)
    if isinstance(data, (str, os.PathLike)):
        data = load_dataset(data)
    env = config.task_spec(task).make()
    seed_everything(seed)
    classifier = fit_on_rewards(data, make_classifier(env, config.train_config()),
                                OPIConfig(max_blocks=config.max_blocks, seed=seed))
    fit_s = time.perf_counter() - t0
    row: dict[str, Any] = {"env_id": TaskSpec(task).env_id, "task": task, "seed": seed,
                           "fingerprint": config.reference_fingerprint(task)}
    for policy in REFERENCE_POLICIES:
        log = evaluate_reference(env, policy, episodes=config.eval_episodes, seed=seed)
        row[policy] = {"mean_reward": log.mean_reward, "success_rate": log.success_rate,
                       "mean_length": log.mean_length}
    env.close()
    row["reward_fit_s"] = fit_s
    return classifier, row


def partition_job(config: SweepConfig, key: CellKey, data: Any, reward_fit: Any) -> dict[str, Any]:
    """OPI with the cell's (T_a, T_c) on ``data`` (Transitions or an .npz path), continuing from
    ``reward_fit`` (g fitted on the reward partition, or a pickle path), and the quotient policy's
    evaluation; returns the cell's result record."""
    import pickle

    from abstraction.compute import set_threads
    from abstraction.opi import OPIConfig
    from experiments.pipeline import PartitionConfig, load_dataset, partition

    t0 = time.perf_counter()
    set_threads(config.threads)
    if isinstance(data, (str, os.PathLike)):
        data = load_dataset(data)
    if isinstance(reward_fit, (str, os.PathLike)):
        with open(reward_fit, "rb") as f:
            reward_fit = pickle.load(f)
    env = config.task_spec(key.task).make()
    pc = PartitionConfig(
        opi=OPIConfig(size_threshold=key.size_threshold, confidence_threshold=key.confidence_threshold,
                      max_blocks=config.max_blocks, max_iterations=config.max_iterations,
                      min_block_area=key.min_block_area),
        train=config.train_config(), eval_episodes=config.eval_episodes, precision=config.precision)
    res = partition(data, env, pc, seed=key.seed, reward_fit=reward_fit)
    env.close()
    q = res.summary["quotient"]
    ev = res.evaluation
    return {**dataclasses.asdict(key), "fingerprint": config.cell_fingerprint(key.task),
            "mean_reward": ev.mean_reward, "success_rate": ev.success_rate, "mean_length": ev.mean_length,
            "num_sa_blocks": q["num_blocks"], "num_state_blocks": q["num_states"],
            "iterations": q["iterations"], "stop_reason": q["stop_reason"],
            "num_transitions": len(data), "goal_transitions": int(np.asarray(data.dones).sum()),
            "g_balanced_accuracy": _final_accuracy(res.opi.classifier), "wall_s": time.perf_counter() - t0}


def _final_accuracy(classifier: Any) -> float | None:
    """Held-out balanced accuracy of g's last fit (None for a classifier without a report)."""
    report = getattr(classifier, "train_report", None)
    return None if report is None else float(report.best_balanced_accuracy)


# ---------------------------------------------------------------------------------- results file
def append_result(path: Path, row: dict[str, Any]) -> None:
    """Append one finished cell as a JSON line (one ``write``, flushed and fsynced)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    append_jsonl(path, row)


def finished_cells(config: SweepConfig, rows: Iterable[dict[str, Any]]) -> dict[tuple, dict[str, Any]]:
    """Rows of this sweep by cell ident; raises SweepError if a row of one of the sweep's tasks was
    produced with other settings (mixing them would corrupt the means)."""
    prints = {TaskSpec(t).env_id: config.cell_fingerprint(t) for t in config.tasks}
    done: dict[tuple, dict[str, Any]] = {}
    for r in rows:
        env_id = r.get("env_id")
        if env_id not in prints:
            continue
        if r.get("fingerprint") != prints[env_id]:
            raise SweepError(f"{RESULTS_FILE} holds {env_id} cells made with other settings "
                             f"(fingerprint {r.get('fingerprint')!r}, this run {prints[env_id]!r}); "
                             f"use another --out or delete the file")
        done[(env_id, int(r["seed"]), int(r["size_threshold"]), float(r["confidence_threshold"]),
              int(r.get("min_block_area", 1)))] = r
    return done


# ---------------------------------------------------------------------------------- driver
@dataclass
class SweepStats:
    """What a call of :func:`run_sweep` did."""

    total_cells: int
    """Cells of the sweep."""
    skipped_cells: int
    """Cells already in the results file."""
    new_cells: int
    """Cells computed by this call."""
    collections: int
    """Datasets collected by this call (the others came from the cache or were not needed)."""
    wall_s: float
    """Wall time of this call."""
    rows: list[dict[str, Any]] = field(default_factory=list)
    """All finished cells of the sweep (old and new)."""
    references: list[dict[str, Any]] = field(default_factory=list)
    """Reference-policy rows of the sweep's (task, seed) pairs (old and new)."""
    collect_summaries: dict[tuple[str, int], dict[str, Any]] = field(default_factory=dict)
    """Summary of each (env id, seed) dataset's collection (from its cache where not collected)."""


def dataset_path(out: Path, config: SweepConfig, task: str, seed: int) -> Path:
    name = TaskSpec(task).env_id.split("/")[-1]
    return out / "datasets" / f"{name}_s{seed}_{config.collect_fingerprint(task)}.npz"


def reward_fit_path(out: Path, config: SweepConfig, task: str, seed: int) -> Path:
    name = TaskSpec(task).env_id.split("/")[-1]
    return out / "datasets" / f"{name}_s{seed}_{config.reward_fit_fingerprint(task)}_g0.pkl"


def finished_references(config: SweepConfig, rows: Iterable[dict[str, Any]]) -> dict[tuple[str, int], dict[str, Any]]:
    """Reference rows of this sweep by (env id, seed); rows made with other settings are ignored
    (they are cheap to recompute and never mixed into the means)."""
    prints = {TaskSpec(t).env_id: config.reference_fingerprint(t) for t in config.tasks}
    return {(r["env_id"], int(r["seed"])): r for r in rows
            if r.get("env_id") in prints and r.get("fingerprint") == prints[r["env_id"]]}


def _save_pickle(path: Path, obj: Any) -> None:
    import pickle

    from experiments.results import atomic_write

    atomic_write(path, pickle.dumps(obj))


def run_sweep(config: SweepConfig, out: Path, *, on_cell: Callable[[dict[str, Any]], None] | None = None,
              on_collect: Callable[[str, int], None] | None = None) -> SweepStats:
    """Run the missing cells of ``config`` and append each to ``out/cells.jsonl`` as it finishes.

    Per (task, seed) the stages are: collect (unless its dataset is cached), prepare (g's reward
    fit and the references, unless both are cached), then the cells, all on one pool so that one
    pair's cells run while another pair collects.
    """
    from abstraction.transitions import Transitions

    t0 = time.perf_counter()
    out = Path(out)
    results = out / RESULTS_FILE
    done = finished_cells(config, read_results(results))
    refs = finished_references(config, read_results(out / REFERENCES_FILE))
    cells = config.cells()
    todo = [c for c in cells if c.ident() not in done]
    skipped = len(cells) - len(todo)
    # seed-major, so that an interrupted campaign has every task at its first seeds
    pairs: dict[tuple[str, int], list[CellKey]] = {(t, s): [] for s in config.seed_values() for t in config.tasks}
    for c in todo:
        pairs[(c.task, c.seed)].append(c)
    runner = make_runner(config)
    pending: dict[Any, tuple[str, Any]] = {}
    collections = 0
    new_rows: list[dict[str, Any]] = []
    summaries: dict[tuple[str, int], dict[str, Any]] = {}

    def summary_path(task: str, seed: int) -> Path:
        return dataset_path(out, config, task, seed).with_suffix(".json")

    def shipped(path: Path, obj: Any | None, load: Callable[[Path], Any]) -> Any:
        if config.ray_address:  # workers may not share this disk
            return runner.put(obj if obj is not None else load(path))
        return str(path)

    def load_pickle(path: Path) -> Any:
        import pickle

        return pickle.loads(path.read_bytes())

    def after_dataset(task: str, seed: int, data: Any | None) -> None:
        fit = reward_fit_path(out, config, task, seed)
        data_arg = shipped(dataset_path(out, config, task, seed), data, Transitions.load)
        if not pairs[(task, seed)] and (TaskSpec(task).env_id, seed) in refs:
            return
        if fit.exists() and (TaskSpec(task).env_id, seed) in refs:
            submit_cells(task, seed, data_arg, shipped(fit, None, load_pickle))
        else:
            pending[runner.submit(prepare_job, config, task, seed, data_arg)] = ("prepare", (task, seed, data_arg))

    def submit_cells(task: str, seed: int, data_arg: Any, fit_arg: Any) -> None:
        for c in pairs[(task, seed)]:
            pending[runner.submit(partition_job, config, c, data_arg, fit_arg)] = ("cell", c)

    try:
        for (task, seed) in pairs:
            path = dataset_path(out, config, task, seed)
            if path.exists():
                if summary_path(task, seed).exists():
                    summaries[(TaskSpec(task).env_id, seed)] = json.loads(summary_path(task, seed).read_text())
                after_dataset(task, seed, None)
            elif pairs[(task, seed)] or (TaskSpec(task).env_id, seed) not in refs:
                pending[runner.submit(collect_job, config, task, seed)] = ("collect", (task, seed))
        while pending:
            for fut in runner.wait_any(set(pending)):
                kind, what = pending.pop(fut)
                value = runner.result(fut)
                if kind == "collect":
                    task, seed = what
                    data, summary = value
                    data.save(dataset_path(out, config, task, seed))
                    write_json(summary_path(task, seed), summary)
                    summaries[(TaskSpec(task).env_id, seed)] = summary
                    collections += 1
                    if on_collect is not None:
                        on_collect(task, seed)
                    after_dataset(task, seed, data)
                elif kind == "prepare":
                    task, seed, data_arg = what
                    classifier, ref_row = value
                    fit = reward_fit_path(out, config, task, seed)
                    _save_pickle(fit, classifier)
                    if (ref_row["env_id"], seed) not in refs:
                        append_jsonl(out / REFERENCES_FILE, ref_row)
                        refs[(ref_row["env_id"], seed)] = ref_row
                    submit_cells(task, seed, data_arg, runner.put(classifier) if config.ray_address else str(fit))
                else:
                    append_result(results, value)
                    new_rows.append(value)
                    if on_cell is not None:
                        on_cell(value)
    except BaseException:
        runner.close(cancel=True)
        raise
    runner.close()
    all_rows = list(done.values()) + new_rows
    return SweepStats(len(cells), skipped, len(new_rows), collections, time.perf_counter() - t0, all_rows,
                      list(refs.values()), summaries)


# ---------------------------------------------------------------------------------- summary / plot
def summarise(config: SweepConfig, rows: list[dict[str, Any]], references: list[dict[str, Any]] = (),
              collect_summaries: dict[tuple[str, int], dict[str, Any]] | None = None) -> dict[str, Any]:
    """Per task and (T_a, T_c): mean / std over seeds of the reward per episode, with raw values;
    per task the reference policies' per-seed rewards, the collecting DQN's per-seed results,
    and the best cell."""
    tasks = {}
    for t in config.tasks:
        env_id = TaskSpec(t).env_id
        refs = sorted((r for r in references if r["env_id"] == env_id), key=lambda r: r["seed"])
        reference = {p: {"seeds": [int(r["seed"]) for r in refs],
                         "rewards": [float(r[p]["mean_reward"]) for r in refs],
                         "mean_reward": float(np.mean([r[p]["mean_reward"] for r in refs])) if refs else None}
                     for p in ("random", "scripted")}
        collected = sorted(((s, c) for (e, s), c in (collect_summaries or {}).items() if e == env_id))
        collection = {"seeds": [s for s, _ in collected],
                      "goal_transitions": [int(c["goal_transitions"]) for _, c in collected],
                      "dqn_success_rate_last50": [float(c["dqn_success_rate_last50"]) for _, c in collected],
                      "wall_s": [float(c.get("wall_s", 0.0)) for _, c in collected]}
        grid = []
        for area, ta, tc in ((a, ta, tc) for a in config.min_block_areas for ta in config.size_thresholds
                             for tc in config.confidence_thresholds):
                sel = sorted((r for r in rows if r["env_id"] == env_id and int(r["size_threshold"]) == int(ta)
                              and float(r["confidence_threshold"]) == float(tc)
                              and int(r.get("min_block_area", 1)) == int(area)), key=lambda r: r["seed"])
                rewards = [float(r["mean_reward"]) for r in sel]
                grid.append({
                    "size_threshold": int(ta), "confidence_threshold": float(tc), "min_block_area": int(area),
                    "projection": "thesis" if area == 1 else f"robust (blocks on >= {area} actions)", "n": len(sel),
                    "mean_reward": float(np.mean(rewards)) if rewards else None,
                    "std_reward": float(np.std(rewards)) if rewards else None,
                    "mean_success_rate": float(np.mean([r["success_rate"] for r in sel])) if sel else None,
                    "seeds": [int(r["seed"]) for r in sel], "rewards": rewards,
                    "success_rates": [float(r["success_rate"]) for r in sel],
                    "num_sa_blocks": [int(r["num_sa_blocks"]) for r in sel],
                    "stop_reasons": [r["stop_reason"] for r in sel],
                    "num_state_blocks": [int(r["num_state_blocks"]) for r in sel],
                    "g_balanced_accuracy": [r.get("g_balanced_accuracy") for r in sel],
                    "cell_wall_s": [float(r["wall_s"]) for r in sel]})
        best_cells = {}
        for area in config.min_block_areas:
            filled = [c for c in grid if c["n"] and c["min_block_area"] == int(area)]
            best = max(filled, key=lambda c: c["mean_reward"]) if filled else None
            best_cells[str(int(area))] = None if best is None else {k: best[k] for k in (
                "size_threshold", "confidence_threshold", "min_block_area", "mean_reward", "std_reward", "n")}
        tasks[t] = {"env_id": env_id, "spec": config.task_spec(t).to_dict(), "cells": grid,
                    "best_cell": best_cells,
                    "stopped_by_iteration_cap": sum(r == "max_iterations" for c in grid for r in c["stop_reasons"]),
                    "references": reference, "collection": collection}
    return {"metric": "mean reward per episode of the quotient-MDP policy (goal = 10, max 10)",
            "scale": config.scale(), "tasks": tasks}


def plot_grid(path: Path, config: SweepConfig, summary: dict[str, Any]) -> Path:
    """Figure 4.5: one panel per task, reward vs T_a, one line per T_c, std error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.results import save_figure

    n = len(config.tasks)
    fig, axes = plt.subplots(1, n, figsize=(4 * n, 3.6), sharey=True, squeeze=False)
    xs = np.arange(len(config.size_thresholds))
    for ax, t in zip(axes[0], config.tasks):
        cells = summary["tasks"][t]["cells"]
        lines = [(area, tc) for area in config.min_block_areas for tc in config.confidence_thresholds]
        k = len(lines)
        for j, (area, tc) in enumerate(lines):
            sel = [c for c in cells if c["confidence_threshold"] == float(tc) and c["min_block_area"] == int(area)]
            m = [np.nan if c["mean_reward"] is None else c["mean_reward"] for c in sel]
            s = [0.0 if c["std_reward"] is None else c["std_reward"] for c in sel]
            off = (j - (k - 1) / 2) * 0.06
            label = f"T_c = {tc:g}" + ("" if area == 1 else f", robust (area >= {area})")
            ax.errorbar(xs + off, m, yerr=s, marker="o" if area == 1 else "s", capsize=3,
                        linestyle="-" if area == 1 else "--", label=label)
        refs = summary["tasks"][t].get("references", {})
        for name, style in (("random", ":"), ("scripted", "--")):
            m = refs.get(name, {}).get("mean_reward")
            if m is not None:
                ax.axhline(m, color="grey", linestyle=style, linewidth=1, label=f"{name} policy")
        ax.set_xticks(xs, [str(v) for v in config.size_thresholds])
        ax.set_xlabel("block size threshold T_a")
        ax.set_title(t)
        ax.set_ylim(-0.5, 10.5)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("reward per episode (max 10)")
    axes[0][-1].legend(fontsize=8)
    sc = summary["scale"]
    fig.suptitle(f"OPI grid search: {config.seeds} seeds, {sc['resolution']} px on {sc['workspace_m']:.3f} m, "
                 f"{sc['transitions']} transitions ({sc['scripted_fraction']:.0%} scripted episodes), "
                 f"{sc['drn_steps']} DRN steps, {sc['episodes']} episodes", fontsize=9)
    return save_figure(fig, path)
