"""Library side of the Figure 4.5 grid search: configuration, jobs, the results file, summary, plot.

A sweep is a set of *cells* ``(task, seed, T_a, T_c)``. Experience is collected once per
``(task, seed)`` (a *collection job*, cached as ``OUT/datasets/<task>_s<seed>_<hash>.npz``);
every cell is then a *partition job*: OPI with size threshold ``T_a`` and confidence threshold
``T_c`` on that dataset, and the quotient policy's mean reward per episode (max 10).

Jobs run on a local :class:`~concurrent.futures.ProcessPoolExecutor` (``spawn``), inline
(``workers=0``), or on a Ray cluster (``ray_address``; ray is imported only then). Only the
driver writes: each finished cell is appended as one JSON line to ``OUT/cells.jsonl`` (with a
fingerprint of the settings that determine its value), so a rerun with the same ``OUT`` skips
the finished cells; a run with other settings refuses the file instead of mixing results.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from envs.task_table import TaskSpec
from experiments.pipeline import PipelineError
from experiments.results import append_jsonl

RESULTS_FILE = "cells.jsonl"
"""Name of the append-only per-cell results file inside ``OUT``."""


class SweepError(PipelineError):
    """Bad sweep configuration or an incompatible results file (message names the value)."""


# ---------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class SweepConfig:
    """Everything that defines a grid search (defaults: the reduced scale of ``scripts.grid_search``)."""

    tasks: tuple[str, ...] = ("stack", "component", "stairs")
    """Task aliases or env ids (thesis Figure 4.4: stack, component, stairs)."""
    size_thresholds: tuple[int, ...] = (5, 20)
    """OPI state-action block size thresholds T_a (>= 0)."""
    confidence_thresholds: tuple[float, ...] = (0.0, 0.9)
    """OPI prediction confidence thresholds T_c (in [0, 1])."""
    seeds: int = 3
    """Seeds per cell (thesis: 20); seed i of the run is ``base_seed + i``."""
    base_seed: int = 0
    """First seed."""
    num_pucks: int | None = None
    """Pucks per task (None: the task's default, 3)."""
    resolution: int = 56
    """Height-map side R in pixels (thesis 112; the 0.448 m table keeps its size: 8 mm a pixel at 56)."""
    collect_steps: int = 300
    """Env steps of experience per (task, seed); all of them form the dataset."""
    scripted_fraction: float = 0.5
    """Fraction of collection episodes played by the scripted solver; the others are uniformly
    random actions (epsilon = 1, the DQN is not trained)."""
    max_blocks: int = 10
    """OPI limit on state-action blocks (thesis pucks: 10)."""
    max_iterations: int = 4
    """OPI iteration limit."""
    train_steps: int = 60
    """Classifier g's optimiser steps per OPI iteration (thesis: 1500)."""
    train_batch: int = 32
    """Classifier mini-batch size (thesis: 64)."""
    eval_episodes: int = 20
    """Evaluation episodes of the quotient policy per cell (thesis: 50)."""
    workers: int = 2
    """Local worker processes (0: run inline in this process); ignored with ``ray_address``."""
    ray_address: str | None = None
    """Ray cluster address (``auto``, ``ray://host:10001``, ...); None: local pool."""
    threads: int = 1
    """Torch threads per job."""
    precision: str = "auto"
    """Classifier g's forward passes: 'auto', 'fp32' or 'bf16' (abstraction.compute)."""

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
        for name in ("seeds", "collect_steps", "max_blocks", "max_iterations", "train_steps",
                     "train_batch", "eval_episodes", "threads", "resolution"):
            if getattr(self, name) < 1:
                raise SweepError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if self.workers < 0:
            raise SweepError(f"workers must be >= 0, got {self.workers!r}")
        if not 0.0 <= self.scripted_fraction <= 1.0:
            raise SweepError(f"scripted_fraction must be in [0, 1], got {self.scripted_fraction!r}")
        if self.resolution % 4:
            raise SweepError(f"resolution must be a multiple of 4 (the DRN downsamples by 4), got {self.resolution}")

    @classmethod
    def tiny(cls, **overrides: Any) -> "SweepConfig":
        """Seconds-long settings for tests: 1 task, 1 seed, a 2 x 1 grid, tiny collection."""
        base = cls(tasks=("stack",), size_thresholds=(0, 5), confidence_thresholds=(0.0,), seeds=1,
                   num_pucks=2, resolution=56, collect_steps=40, max_iterations=2, train_steps=5,
                   train_batch=8, eval_episodes=2, workers=0)
        return dataclasses.replace(base, **overrides)

    @classmethod
    def full(cls, **overrides: Any) -> "SweepConfig":
        """Thesis scale (112 px, 20 seeds, 1500 classifier steps, 50 evaluation episodes): days on a CPU."""
        base = cls(size_thresholds=(10, 50, 100, 200), confidence_thresholds=(0.0, 0.5, 0.9), seeds=20,
                   resolution=112, collect_steps=10_000, max_iterations=20, train_steps=1500,
                   train_batch=64, eval_episodes=50)
        return dataclasses.replace(base, **overrides)

    # ---------------------------------------------------------------- derived
    def task_spec(self, task: str) -> TaskSpec:
        return TaskSpec(task, num_pucks=self.num_pucks, resolution=self.resolution)

    def seed_values(self) -> list[int]:
        return [self.base_seed + i for i in range(self.seeds)]

    def collect_fingerprint(self, task: str) -> str:
        """Hash of what determines a (task, seed) dataset."""
        keys = {"task": self.task_spec(task).to_dict(), "steps": self.collect_steps,
                "scripted_fraction": self.scripted_fraction}
        return _hash(keys)

    def cell_fingerprint(self, task: str) -> str:
        """Hash of what determines a cell's value besides (seed, T_a, T_c)."""
        keys = {"collect": self.collect_fingerprint(task), "max_blocks": self.max_blocks,
                "max_iterations": self.max_iterations, "train_steps": self.train_steps,
                "train_batch": self.train_batch, "eval_episodes": self.eval_episodes,
                "threads": self.threads, "g_optimiser": "classifier default"}
        return _hash(keys)

    def cells(self) -> list["CellKey"]:
        """Every cell of the sweep, task-major."""
        return [CellKey(TaskSpec(t).env_id, t, s, int(ta), float(tc)) for t in self.tasks
                for s in self.seed_values() for ta in self.size_thresholds for tc in self.confidence_thresholds]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _hash(obj: Any) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:12]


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

    def ident(self) -> tuple[str, int, int, float]:
        return (self.env_id, self.seed, self.size_threshold, self.confidence_threshold)


# ---------------------------------------------------------------------------------- jobs
def collect_job(config: SweepConfig, task: str, seed: int) -> Any:
    """Scripted + random experience for (task, seed): a :class:`~abstraction.transitions.Transitions`."""
    from abstraction.compute import set_threads
    from agents.dqn import DQNConfig
    from experiments.pipeline import CollectConfig, collect

    set_threads(config.threads)
    env = config.task_spec(task).make()
    steps = config.collect_steps
    dqn = DQNConfig(replay_capacity=max(steps, 1), learning_starts=10**12, epsilon_start=1.0,
                    epsilon_end=1.0, device="cpu")
    res = collect(env, CollectConfig(steps=steps, num_transitions=steps,
                                     scripted_fraction=config.scripted_fraction, dqn=dqn), seed=seed)
    env.close()
    return res.transitions


def partition_job(config: SweepConfig, key: CellKey, data: Any) -> dict[str, Any]:
    """OPI with the cell's (T_a, T_c) on ``data`` (Transitions or an .npz path) and the quotient
    policy's evaluation; returns the cell's result record."""
    from abstraction.compute import set_threads
    from abstraction.opi import OPIConfig
    from experiments.pipeline import PartitionConfig, load_dataset, make_classifier, partition

    t0 = time.perf_counter()
    set_threads(config.threads)
    if isinstance(data, (str, os.PathLike)):
        data = load_dataset(data)
    env = config.task_spec(key.task).make()
    pc = PartitionConfig(
        opi=OPIConfig(size_threshold=key.size_threshold, confidence_threshold=key.confidence_threshold,
                      max_blocks=config.max_blocks, max_iterations=config.max_iterations),
        # g's own optimiser and learning rate (the DRN: momentum SGD), at the sweep's budget
        train=dataclasses.replace(make_classifier(env).config, steps=config.train_steps,
                                  batch_size=config.train_batch,
                                  eval_every=max(1, config.train_steps // 3), device="cpu",
                                  precision=config.precision),
        eval_episodes=config.eval_episodes)
    res = partition(data, env, pc, seed=key.seed)
    env.close()
    q = res.summary["quotient"]
    ev = res.evaluation
    return {**dataclasses.asdict(key), "fingerprint": config.cell_fingerprint(key.task),
            "mean_reward": ev.mean_reward, "success_rate": ev.success_rate, "mean_length": ev.mean_length,
            "num_sa_blocks": q["num_blocks"], "num_state_blocks": q["num_states"],
            "iterations": q["iterations"], "stop_reason": q["stop_reason"],
            "num_transitions": len(data), "goal_transitions": int(np.asarray(data.dones).sum()),
            "wall_s": time.perf_counter() - t0}


# ---------------------------------------------------------------------------------- results file
def read_results(path: Path) -> list[dict[str, Any]]:
    """Finished cells of ``path`` (a torn last line from an interrupted append is ignored)."""
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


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
        done[(env_id, int(r["seed"]), int(r["size_threshold"]), float(r["confidence_threshold"]))] = r
    return done


# ---------------------------------------------------------------------------------- executors
class _LocalRunner:
    """Jobs on a spawn process pool, or inline with ``workers=0``."""

    def __init__(self, workers: int) -> None:
        self.pool = None
        if workers > 0:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        if self.pool is not None:
            return self.pool.submit(fn, *args)
        from concurrent.futures import Future

        fut: Future = Future()
        try:
            fut.set_result(fn(*args))
        except BaseException as exc:  # noqa: BLE001 -- re-raised by result()
            fut.set_exception(exc)
        return fut

    def wait_any(self, pending: set[Any]) -> set[Any]:
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        return set(done)

    @staticmethod
    def result(fut: Any) -> Any:
        return fut.result()

    def put(self, obj: Any) -> Any:
        return obj

    def close(self, cancel: bool = False) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=not cancel, cancel_futures=cancel)


def check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Raise :class:`SweepError` unless a TCP connection to a ``host:port`` (or
    ``ray://host:port``) cluster address opens within ``timeout_s``.

    ``ray.init`` retries an unreachable address for minutes; this fails in seconds with the
    address named. ``auto`` and other non-``host:port`` forms are left to ray.
    """
    import socket

    target = address.split("://", 1)[-1]
    host, sep, port = target.rpartition(":")
    if not sep or not port.isdigit():
        return
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise SweepError(f"cannot reach the Ray cluster at {address!r} ({exc.strerror or exc}); start one "
                         f"with `ray get-auth-token --generate` and `ray start --head`, or check the "
                         f"address") from None


class _RayRunner:
    """Jobs as Ray tasks on the cluster at ``address``."""

    def __init__(self, address: str, threads: int) -> None:
        try:
            import ray
        except ImportError:
            raise SweepError(f"--ray-address {address!r} needs ray, which is not installed; "
                             f"install the extra: pip install -e '.[sweeps]'") from None
        self.ray = ray
        if not ray.is_initialized():
            check_reachable(address)
            try:
                ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
            except (ConnectionError, ray.exceptions.RaySystemError, RuntimeError) as exc:
                raise SweepError(f"cannot connect to the Ray cluster at {address!r}: "
                                 f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
        self.remote = {}
        self.threads = threads

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        if fn not in self.remote:
            self.remote[fn] = self.ray.remote(num_cpus=self.threads)(fn)
        return self.remote[fn].remote(*args)

    def wait_any(self, pending: set[Any]) -> set[Any]:
        done, _ = self.ray.wait(list(pending), num_returns=1)
        return set(done)

    def result(self, ref: Any) -> Any:
        return self.ray.get(ref)

    def put(self, obj: Any) -> Any:
        return self.ray.put(obj)

    def close(self, cancel: bool = False) -> None:
        pass


def make_runner(config: SweepConfig) -> Any:
    if config.ray_address:
        return _RayRunner(config.ray_address, config.threads)
    return _LocalRunner(config.workers)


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


def dataset_path(out: Path, config: SweepConfig, task: str, seed: int) -> Path:
    name = TaskSpec(task).env_id.split("/")[-1]
    return out / "datasets" / f"{name}_s{seed}_{config.collect_fingerprint(task)}.npz"


def run_sweep(config: SweepConfig, out: Path, *, on_cell: Callable[[dict[str, Any]], None] | None = None,
              on_collect: Callable[[str, int], None] | None = None) -> SweepStats:
    """Run the missing cells of ``config`` and append each to ``out/cells.jsonl`` as it finishes."""
    from abstraction.transitions import Transitions

    t0 = time.perf_counter()
    out = Path(out)
    results = out / RESULTS_FILE
    done = finished_cells(config, read_results(results))
    cells = config.cells()
    todo = [c for c in cells if c.ident() not in done]
    skipped = len(cells) - len(todo)
    by_dataset: dict[tuple[str, int], list[CellKey]] = {}
    for c in todo:
        by_dataset.setdefault((c.task, c.seed), []).append(c)
    runner = make_runner(config)
    pending: dict[Any, tuple[str, Any]] = {}
    collections = 0
    new_rows: list[dict[str, Any]] = []

    def submit_cells(task: str, seed: int, data_arg: Any) -> None:
        for c in by_dataset[(task, seed)]:
            pending[runner.submit(partition_job, config, c, data_arg)] = ("cell", c)

    def data_arg(path: Path, data: Any | None) -> Any:
        if config.ray_address:  # workers may not share this disk
            return runner.put(data if data is not None else Transitions.load(path))
        return str(path)

    try:
        for (task, seed) in by_dataset:
            path = dataset_path(out, config, task, seed)
            if path.exists():
                submit_cells(task, seed, data_arg(path, None))
            else:
                pending[runner.submit(collect_job, config, task, seed)] = ("collect", (task, seed))
        while pending:
            for fut in runner.wait_any(set(pending)):
                kind, what = pending.pop(fut)
                value = runner.result(fut)
                if kind == "collect":
                    task, seed = what
                    path = dataset_path(out, config, task, seed)
                    value.save(path)
                    collections += 1
                    if on_collect is not None:
                        on_collect(task, seed)
                    submit_cells(task, seed, data_arg(path, value))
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
    return SweepStats(len(cells), skipped, len(new_rows), collections, time.perf_counter() - t0, all_rows)


# ---------------------------------------------------------------------------------- summary / plot
def summarise(config: SweepConfig, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per task and (T_a, T_c): mean / std over seeds of the reward per episode, with raw values."""
    tasks = {}
    for t in config.tasks:
        env_id = TaskSpec(t).env_id
        grid = []
        for ta in config.size_thresholds:
            for tc in config.confidence_thresholds:
                sel = sorted((r for r in rows if r["env_id"] == env_id and int(r["size_threshold"]) == int(ta)
                              and float(r["confidence_threshold"]) == float(tc)), key=lambda r: r["seed"])
                rewards = [float(r["mean_reward"]) for r in sel]
                grid.append({
                    "size_threshold": int(ta), "confidence_threshold": float(tc), "n": len(sel),
                    "mean_reward": float(np.mean(rewards)) if rewards else None,
                    "std_reward": float(np.std(rewards)) if rewards else None,
                    "mean_success_rate": float(np.mean([r["success_rate"] for r in sel])) if sel else None,
                    "seeds": [int(r["seed"]) for r in sel], "rewards": rewards,
                    "success_rates": [float(r["success_rate"]) for r in sel],
                    "num_sa_blocks": [int(r["num_sa_blocks"]) for r in sel],
                    "stop_reasons": [r["stop_reason"] for r in sel],
                    "cell_wall_s": [float(r["wall_s"]) for r in sel]})
        tasks[t] = {"env_id": env_id, "spec": config.task_spec(t).to_dict(), "cells": grid}
    return {"metric": "mean reward per episode of the quotient-MDP policy (goal = 10, max 10)",
            "tasks": tasks}


def plot_grid(path: Path, config: SweepConfig, summary: dict[str, Any]) -> Path:
    """Figure 4.5: one panel per task, reward vs T_a, one line per T_c, std error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.results import save_figure

    n = len(config.tasks)
    fig, axes = plt.subplots(1, n, figsize=(4 * n, 3.6), sharey=True, squeeze=False)
    xs = np.arange(len(config.size_thresholds))
    k = len(config.confidence_thresholds)
    for ax, t in zip(axes[0], config.tasks):
        cells = summary["tasks"][t]["cells"]
        for j, tc in enumerate(config.confidence_thresholds):
            sel = [c for c in cells if c["confidence_threshold"] == float(tc)]
            m = [np.nan if c["mean_reward"] is None else c["mean_reward"] for c in sel]
            s = [0.0 if c["std_reward"] is None else c["std_reward"] for c in sel]
            off = (j - (k - 1) / 2) * 0.06
            ax.errorbar(xs + off, m, yerr=s, marker="o", capsize=3, label=f"T_c = {tc:g}")
        ax.set_xticks(xs, [str(v) for v in config.size_thresholds])
        ax.set_xlabel("block size threshold T_a")
        ax.set_title(t)
        ax.set_ylim(-0.5, 10.5)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("reward per episode (max 10)")
    axes[0][-1].legend(fontsize=8)
    fig.suptitle(f"OPI grid search, {config.seeds} seeds, {config.resolution} px", fontsize=10)
    return save_figure(fig, path)
