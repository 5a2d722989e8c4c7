"""Library side of thesis Table 4.1: options transfer against two DQN baselines, trial by trial.

A *row* is a (source task, target task) pair; a *trial* of a row runs the three methods of
:data:`agents.transfer.METHODS` on the target task with trial seed ``base_seed + i`` and records
the env steps until the goal is reached in at least 80% of a 50-episode window (``None``: never).

Work shared between trials and rows runs once and is cached under ``OUT/sources/``:

* per source task, its *dataset* (Algorithm 2: the thesis DQN, the declared scripted share, the
  newest transitions) and the source DQN's *weights* (the shared-weights baseline), collected
  with ``base_seed``, as the original collected one dataset per source task for all trials;
* per (source task, trial), the source *partition*: OPI on that dataset with the trial's seed
  (g and the quotient MDP the options are made of), shared by every row with that source.

Each (row, trial, method) is one job; its result is appended to ``OUT/trials.jsonl`` with a
fingerprint of the settings behind it, so an interrupted campaign continues where it stopped
and a run with other settings refuses the file. Jobs run on the runners of
:mod:`experiments.jobs` (local process pool, inline, or Ray).
"""

from __future__ import annotations

import dataclasses
import io
import os
import pickle
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.transfer import OPTION_METHODS
from envs.pucks import DEFAULT_WORKSPACE_SIZE
from envs.task_table import TaskSpec
from experiments.jobs import CampaignConfig, fingerprint, jsonable, make_runner, read_results
from experiments.pipeline import PipelineError
from experiments.results import append_jsonl, atomic_write, write_json

TRIALS_FILE = "trials.jsonl"
"""Append-only per-(row, trial, method) results inside ``OUT``."""

METHOD_NAMES = {"options": "options", "dqn": "dqn", "dqn_shared_weights": "shared_weights",
                "goal_option": "goal_option"}
"""Method id (agents.transfer) -> the column name of ``table_4_1.json``."""


class TableError(PipelineError):
    """Bad Table 4.1 configuration or an incompatible results file (message names the value)."""


@dataclass(frozen=True)
class TransferRow:
    """One row of Table 4.1: transfer from a source task to a target task."""

    source: str
    """Source goal kind (``stack``, ``two_stacks``, ``component``, ``stairs``)."""
    source_pucks: int
    """Pucks in the source task."""
    target: str
    """Target goal kind."""
    target_pucks: int
    """Pucks in the target task."""
    thesis: dict[str, tuple[float, float]] | None = None
    """The thesis's mean and std steps per column, where this project knows them."""

    @property
    def key(self) -> str:
        return f"{self.source}{self.source_pucks}-{self.target}{self.target_pucks}"

    @property
    def source_key(self) -> str:
        return f"{self.source}{self.source_pucks}"

    @property
    def label(self) -> str:
        return f"{self.source_pucks} {self.source.replace('_', ' ')} -> {self.target_pucks} {self.target.replace('_', ' ')}"


TABLE_4_1: tuple[TransferRow, ...] = (
    TransferRow("stack", 2, "stack", 3, {"options": (2558, 910), "dqn": (5335, 1540), "shared_weights": (10174, 5855)}),
    TransferRow("stack", 3, "two_stacks", 4),
    TransferRow("stack", 2, "stairs", 3),
    TransferRow("component", 3, "stack", 3),
    TransferRow("stairs", 3, "component", 3),
    TransferRow("stack", 2, "two_stacks", 4),
    TransferRow("stack", 2, "component", 3),
    TransferRow("stack", 3, "component", 3),
    TransferRow("stack", 3, "stairs", 3),
    TransferRow("component", 3, "stairs", 3),
    TransferRow("stairs", 3, "stack", 3),
)
"""The 11 rows. The first five are the ones the thesis's text and this project's issues name;
the other six complete the source x target pairs of the four puck tasks. Only the first row's
thesis values are recorded here (DESIGN.md)."""

ROWS = {r.key: r for r in TABLE_4_1}
"""Row key (``stack2-stack3``) -> row."""

PRIORITY_ROWS = ("stack2-stack3", "stack3-two_stacks4", "stack2-stairs3", "component3-stack3")
"""Rows the reported run must have at least ``trials`` trials of (the issue's list)."""


@dataclass(frozen=True)
class TableConfig(CampaignConfig):
    """Everything that defines a Table 4.1 campaign (defaults: the reported reduced scale)."""

    rows: tuple[str, ...] = tuple(r.key for r in TABLE_4_1)
    """Row keys to run, in priority order (see :data:`ROWS`)."""
    trials: int = 5
    """Trials per row (thesis: 10); trial i has seed ``base_seed + i``."""
    base_seed: int = 0
    """First trial seed, also the seed of every source collection."""
    resolution: int = 112
    """Height-map side R in pixels (thesis 112) on the 0.448 m table (ignored in a grid world)."""
    grid_size: int | None = None
    """C of a C x C grid world (Figure 4.2: 4); None: the continuous pucks world (Table 4.1)."""
    source_steps: int = 10_000
    """Env steps of the source DQN (thesis: 40k for 2 pucks, 800k for 3)."""
    source_transitions: int = 10_000
    """Newest source transitions kept for OPI (thesis: 20k)."""
    source_scripted_fraction: float = 0.5
    """Fraction of source episodes played by the scripted solver (thesis: 0)."""
    source_exploration_steps: int | None = None
    """Source epsilon annealing steps (None: half the run, the original's 2-puck collection)."""
    train_steps: int = 300
    """DRN steps per OPI iteration on the thesis schedule (thesis: 1500)."""
    size_threshold: int = 200
    """OPI T_a."""
    confidence_threshold: float = 0.9
    """OPI T_c."""
    max_blocks: int = 10
    """OPI block limit (thesis pucks: 10)."""
    max_iterations: int = 20
    """OPI iteration limit."""
    target_steps: int = 10_000
    """Env steps per method on the target task."""
    methods: tuple[str, ...] = ("options", "dqn", "dqn_shared_weights")
    """Methods to run (agents.transfer.METHODS)."""

    def __post_init__(self) -> None:
        from agents.transfer import ALL_METHODS

        if not self.rows:
            raise TableError("no rows given")
        for r in self.rows:
            if r not in ROWS:
                raise TableError(f"unknown row {r!r}; expected one of {', '.join(ROWS)}")
        for m in self.methods:
            if m not in ALL_METHODS:
                raise TableError(f"unknown method {m!r}; expected one of {', '.join(ALL_METHODS)}")
        if self.grid_size is not None and self.grid_size < 2:
            raise TableError(f"grid_size must be >= 2 or None, got {self.grid_size!r}")
        for name in ("trials", "resolution", "source_steps", "source_transitions", "train_steps",
                     "max_blocks", "max_iterations", "target_steps"):
            if getattr(self, name) < 1:
                raise TableError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if self.source_transitions > self.source_steps:
            raise TableError(f"source_transitions={self.source_transitions} exceeds source_steps={self.source_steps}")
        if not 0.0 <= self.source_scripted_fraction <= 1.0:
            raise TableError(f"source_scripted_fraction must be in [0, 1], got {self.source_scripted_fraction!r}")
        self.check_campaign(TableError)
        if self.resolution % 4:
            raise TableError(f"resolution must be a multiple of 4 (the DRN downsamples by 4), got {self.resolution}")

    @classmethod
    def tiny(cls, **overrides: Any) -> TableConfig:
        """Seconds-long settings for tests: one row, one trial, tiny budgets."""
        base = cls(rows=("stack2-stack3",), trials=1, resolution=32, source_steps=120, source_transitions=120,
                   train_steps=6, size_threshold=2, confidence_threshold=0.0, max_iterations=2,
                   target_steps=80, workers=0)
        return dataclasses.replace(base, **overrides)

    @classmethod
    def full(cls, **overrides: Any) -> TableConfig:
        """Thesis scale: 10 trials, 112 px, 40k-step sources keeping 20k transitions, no scripted
        episodes, 1500 DRN steps, 20k target steps per method (the original's 3-puck sources ran
        800k steps: add ``source_steps=800_000, source_exploration_steps=40_000``)."""
        base = cls(trials=10, source_steps=40_000, source_transitions=20_000, source_scripted_fraction=0.0,
                   train_steps=1500, target_steps=20_000)
        return dataclasses.replace(base, **overrides)

    # ---------------------------------------------------------------- derived
    def row(self, key: str) -> TransferRow:
        return ROWS[key]

    @property
    def is_grid(self) -> bool:
        return self.grid_size is not None

    def spec(self, task: str, pucks: int) -> TaskSpec:
        if self.is_grid:
            return TaskSpec(task, num_pucks=pucks, grid_size=self.grid_size)
        return TaskSpec(task, num_pucks=pucks, resolution=self.resolution)

    def trial_seeds(self) -> list[int]:
        return [self.base_seed + i for i in range(self.trials)]

    def collect_config(self) -> Any:
        from experiments.pipeline import CollectConfig

        return CollectConfig.thesis(self.is_grid, self.source_steps, num_transitions=self.source_transitions,
                                    scripted_fraction=self.source_scripted_fraction,
                                    exploration_steps=self.source_exploration_steps, device="cpu",
                                    precision=self.precision)

    def partition_config(self) -> Any:
        from abstraction.classifiers.training import TrainConfig
        from abstraction.opi import OPIConfig
        from experiments.pipeline import PartitionConfig

        return PartitionConfig(
            opi=OPIConfig(size_threshold=self.size_threshold, confidence_threshold=self.confidence_threshold,
                          max_blocks=self.max_blocks, max_iterations=self.max_iterations),
            # the grid world's g is the CNN with its own (thesis 4.1) settings
            train=None if self.is_grid else TrainConfig.thesis_drn(self.train_steps, device="cpu",
                                                                   precision=self.precision),
            precision=self.precision)

    def transfer_config(self) -> Any:
        from agents.transfer import TransferConfig

        config = TransferConfig.thesis(self.is_grid, self.target_steps)
        return dataclasses.replace(config, dqn=dataclasses.replace(config.dqn, device="cpu", precision=self.precision))

    def source_fingerprint(self, row: TransferRow) -> str:
        return fingerprint({"source": self.spec(row.source, row.source_pucks).to_dict(), "seed": self.base_seed,
                            "collect": jsonable(self.collect_config()), "threads": self.threads})

    def partition_fingerprint(self, row: TransferRow) -> str:
        return fingerprint({"source": self.source_fingerprint(row), "partition": jsonable(self.partition_config())})

    def trial_fingerprint(self, row: TransferRow) -> str:
        """What a (row, trial, method) value depends on besides the trial seed and the method."""
        return fingerprint({"partition": self.partition_fingerprint(row),
                            "target": self.spec(row.target, row.target_pucks).to_dict(),
                            "transfer": jsonable(self.transfer_config())})

    def jobs(self) -> list[TrialKey]:
        """Every (row, trial, method), trial-major within the row order (first trials first)."""
        return [TrialKey(r, s, m) for s in self.trial_seeds() for r in self.rows for m in self.methods]

    def scale(self) -> dict[str, Any]:
        world = {"grid_size": self.grid_size} if self.is_grid else {
            "resolution": self.resolution, "workspace_m": DEFAULT_WORKSPACE_SIZE,
            "pixel_m": DEFAULT_WORKSPACE_SIZE / self.resolution}
        return {**world,
                "trials": self.trials, "source_steps": self.source_steps,
                "source_transitions": self.source_transitions,
                "source_scripted_fraction": self.source_scripted_fraction, "drn_steps": self.train_steps,
                "size_threshold": self.size_threshold, "confidence_threshold": self.confidence_threshold,
                "max_blocks": self.max_blocks, "target_steps": self.target_steps,
                "window": 50, "threshold": 0.8}

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class TrialKey:
    """One (row, trial, method) job."""

    row: str
    """Row key."""
    seed: int
    """Trial seed."""
    method: str
    """agents.transfer method id."""

    def ident(self) -> tuple[str, int, str]:
        return (self.row, self.seed, self.method)


# ---------------------------------------------------------------------------------- jobs
def source_job(config: TableConfig, row_key: str) -> tuple[Any, bytes, dict[str, Any]]:
    """Algorithm 2 on the row's source task with ``base_seed``: the dataset, the source DQN's
    weights (``torch.save`` bytes) and a summary of the run."""
    import torch

    from abstraction.compute import set_threads
    from experiments.pipeline import collect

    t0 = time.perf_counter()
    set_threads(config.threads)
    row = config.row(row_key)
    env = config.spec(row.source, row.source_pucks).make()
    res = collect(env, config.collect_config(), seed=config.base_seed)
    env.close()
    buf = io.BytesIO()
    torch.save(res.agent.weights_state(), buf)
    summary = {k: v for k, v in res.summary.items() if k != "curve"}
    return res.transitions, buf.getvalue(), {**summary, "wall_s": time.perf_counter() - t0}


def partition_job(config: TableConfig, row_key: str, seed: int, data: Any) -> dict[str, Any]:
    """OPI on the source dataset with trial seed ``seed``: g, the quotient MDP and a summary."""
    from abstraction.compute import set_threads
    from abstraction.opi import online_partition_iteration
    from agents.quotient_agent import QuotientAgent
    from experiments.pipeline import load_dataset, make_classifier, quotient_summary
    from sim.seeding import seed_everything

    t0 = time.perf_counter()
    set_threads(config.threads)
    if isinstance(data, (str, os.PathLike)):
        data = load_dataset(data)
    row = config.row(row_key)
    env = config.spec(row.source, row.source_pucks).make()
    pc = config.partition_config()
    seed_everything(seed)
    classifier = make_classifier(env, pc.train, pc.precision)
    env.close()
    result = online_partition_iteration(data, classifier, dataclasses.replace(pc.opi, seed=seed))
    agent = QuotientAgent.from_opi(result, data.rewards, gamma=pc.gamma,
                                   confidence_threshold=pc.opi.confidence_threshold, seed=seed)
    return {"classifier": result.classifier, "quotient": agent.quotient,
            "summary": {**quotient_summary(result, agent), "wall_s": time.perf_counter() - t0}}


def method_job(config: TableConfig, key: TrialKey, partition: Any, weights: Any) -> dict[str, Any]:
    """One method of one trial on the row's target task; returns its appended result row."""
    from abstraction.compute import set_threads
    from agents.transfer import make_options, run_method
    from sim.seeding import seed_everything

    t0 = time.perf_counter()
    set_threads(config.threads)
    row = config.row(key.row)
    if isinstance(partition, (str, os.PathLike)):
        partition = pickle.loads(Path(partition).read_bytes())
    tc = config.transfer_config()
    options, classifier, quotient = [], None, None
    if key.method in OPTION_METHODS:
        classifier = partition["classifier"]
        options = make_options(partition["quotient"], tc.gamma, config.confidence_threshold)
        quotient = {k: partition["summary"][k] for k in ("num_states", "num_blocks", "iterations", "stop_reason")}
    base = {**dataclasses.asdict(key), "fingerprint": config.trial_fingerprint(row)}
    if key.method == "goal_option":
        options = [o for o in options if o.target_is_terminal]
    if key.method == "goal_option" and not options:
        # the trial's partition has no abstract goal state: nothing to run, and not a "never"
        return {**base, "skipped": "the source partition has no option reaching the goal",
                "num_options": len(options), "source_quotient": quotient, "wall_s": time.perf_counter() - t0}
    env = config.spec(row.target, row.target_pucks).make()
    seed_everything(key.seed)
    res = run_method(key.method, env, tc, seed=key.seed, options=options, classifier=classifier,
                     source_weights=weights if key.method == "dqn_shared_weights" else None)
    env.close()
    curve = res["curve"]
    return {**base, "steps_to_threshold": res["steps_to_threshold"], "final_success_rate": res["final_success_rate"],
            "episodes": res["episodes"], "end_steps": curve["end_steps"], "successes": curve["successes"],
            "returns": curve["returns"],
            "num_options": len(options), "source_quotient": quotient, "wall_s": time.perf_counter() - t0}


# ---------------------------------------------------------------------------------- driver
def finished_trials(config: TableConfig, rows: Iterable[dict[str, Any]]) -> dict[tuple, dict[str, Any]]:
    """Results of this campaign by (row, seed, method); raises TableError for a result of one of
    its rows made with other settings."""
    prints = {k: config.trial_fingerprint(config.row(k)) for k in config.rows}
    done: dict[tuple, dict[str, Any]] = {}
    for r in rows:
        if r.get("row") not in prints:
            continue
        if r.get("fingerprint") != prints[r["row"]]:
            raise TableError(f"{TRIALS_FILE} holds {r['row']} trials made with other settings "
                             f"(fingerprint {r.get('fingerprint')!r}, this run {prints[r['row']]!r}); "
                             f"use another --out or delete the file")
        done[(r["row"], int(r["seed"]), r["method"])] = r
    return done


@dataclass
class TableStats:
    """What a call of :func:`run_table` did."""

    total_jobs: int
    skipped_jobs: int
    new_jobs: int
    wall_s: float
    rows: list[dict[str, Any]] = field(default_factory=list)
    """Every finished (row, trial, method) result (old and new)."""
    sources: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Collection summary per source task."""
    partitions: dict[tuple[str, int], dict[str, Any]] = field(default_factory=dict)
    """Quotient summary per (source task, trial seed)."""


def run_table(config: TableConfig, out: Path, *, on_result: Callable[[dict[str, Any]], None] | None = None) -> TableStats:
    """Run the missing (row, trial, method) jobs of ``config``, appending each as it finishes."""
    t0 = time.perf_counter()
    out = Path(out)
    results = out / TRIALS_FILE
    done = finished_trials(config, read_results(results))
    jobs = config.jobs()
    todo = [j for j in jobs if j.ident() not in done]
    runner = make_runner(config)
    pending: dict[Any, tuple[str, Any]] = {}
    new_rows: list[dict[str, Any]] = []
    sources: dict[str, dict[str, Any]] = {}
    partitions: dict[tuple[str, int], dict[str, Any]] = {}
    src_dir = out / "sources"

    def paths(row: TransferRow) -> tuple[Path, Path, Path]:
        stem = src_dir / f"{row.source_key}_{config.source_fingerprint(row)}"
        return stem.with_suffix(".npz"), stem.with_name(stem.name + "_dqn.pt"), stem.with_suffix(".json")

    def partition_path(row: TransferRow, seed: int) -> Path:
        return src_dir / f"{row.source_key}_t{seed}_{config.partition_fingerprint(row)}.pkl"

    def ship(path: Path) -> Any:
        return runner.put(path.read_bytes() if path.suffix != ".npz" else _load(path)) if config.ray_address else str(path)

    waiting_source: dict[str, list[TrialKey]] = {}
    waiting_partition: dict[tuple[str, int], list[TrialKey]] = {}

    def submit_method(key: TrialKey) -> None:
        row = config.row(key.row)
        data_path, weights_path, _ = paths(row)
        if key.method != "dqn" and not data_path.exists():  # DQN from scratch needs no source
            if row.source_key not in waiting_source:
                pending[runner.submit(source_job, config, key.row)] = ("source", row)
            waiting_source.setdefault(row.source_key, []).append(key)
            return
        partition: Any = None
        if key.method in OPTION_METHODS:
            ppath = partition_path(row, key.seed)
            if not ppath.exists():
                pk = (row.source_key, key.seed)
                if pk not in waiting_partition:
                    pending[runner.submit(partition_job, config, key.row, key.seed, ship(data_path))] = ("partition", (row, key.seed))
                waiting_partition.setdefault(pk, []).append(key)
                return
            partition = _partition_arg(config, runner, ppath)
        weights = _weights_arg(config, runner, weights_path) if key.method == "dqn_shared_weights" else None
        pending[runner.submit(method_job, config, key, partition, weights)] = ("method", key)

    try:
        for key in todo:
            submit_method(key)
        while pending:
            for fut in runner.wait_any(set(pending)):
                kind, what = pending.pop(fut)
                value = runner.result(fut)
                if kind == "source":
                    data, weights, summary = value
                    row = what
                    data_path, weights_path, summary_path = paths(row)
                    atomic_write(weights_path, weights)
                    write_json(summary_path, summary)
                    data.save(data_path)  # last: its presence means the source is complete
                    sources[row.source_key] = summary
                    for key in waiting_source.pop(row.source_key, []):
                        submit_method(key)
                elif kind == "partition":
                    row, seed = what
                    atomic_write(partition_path(row, seed), pickle.dumps(value))
                    partitions[(row.source_key, seed)] = value["summary"]
                    for key in waiting_partition.pop((row.source_key, seed), []):
                        submit_method(key)
                else:
                    append_jsonl(results, value)
                    new_rows.append(value)
                    if on_result is not None:
                        on_result(value)
    except BaseException:
        runner.close(cancel=True)
        raise
    runner.close()
    for k in config.rows:
        row = config.row(k)
        _, _, summary_path = paths(row)
        if row.source_key not in sources and summary_path.exists():
            sources[row.source_key] = _read_json(summary_path)
        for seed in config.trial_seeds():
            ppath = partition_path(row, seed)
            if (row.source_key, seed) not in partitions and ppath.exists():
                partitions[(row.source_key, seed)] = pickle.loads(ppath.read_bytes())["summary"]
    return TableStats(len(jobs), len(jobs) - len(todo), len(new_rows), time.perf_counter() - t0,
                      list(done.values()) + new_rows, sources, partitions)


def _load(path: Path) -> Any:
    from abstraction.transitions import Transitions

    return Transitions.load(path)


def _read_json(path: Path) -> Any:
    import json

    return json.loads(path.read_text())


def _partition_arg(config: TableConfig, runner: Any, path: Path) -> Any:
    return runner.put(pickle.loads(path.read_bytes())) if config.ray_address else str(path)


def _weights_arg(config: TableConfig, runner: Any, path: Path) -> Any:
    if not config.ray_address:
        return str(path)
    import torch

    return runner.put(torch.load(io.BytesIO(path.read_bytes()), map_location="cpu", weights_only=True))


# ---------------------------------------------------------------------------------- summary / plot
def welch_p(a: list[float], b: list[float]) -> float | None:
    """Two-sided Welch's t-test p-value of ``a`` against ``b`` (None with fewer than 2 values in
    either or no variance at all)."""
    from scipy import stats

    if len(a) < 2 or len(b) < 2 or (np.var(a) == 0 and np.var(b) == 0):
        return None
    return float(stats.ttest_ind(a, b, equal_var=False).pvalue)


def summarise(config: TableConfig, rows: list[dict[str, Any]], sources: dict[str, dict[str, Any]] | None = None,
              partitions: dict[tuple[str, int], dict[str, Any]] | None = None) -> dict[str, Any]:
    """``table_4_1.json``'s rows: per-trial steps (null: never) per column, mean / std over the
    trials that reached 80%, Welch p-values of options against each baseline (on those trials),
    and whether the row is complete."""
    out = []
    for k in config.rows:
        row = config.row(k)
        trials: dict[str, list[int | None]] = {}
        curves: dict[str, list[dict[str, Any]]] = {}
        skipped: dict[str, int] = {}
        for m in config.methods:
            mine = [r for r in rows if r["row"] == k and r["method"] == m]
            skipped[METHOD_NAMES[m]] = sum("skipped" in r for r in mine)
            sel = sorted((r for r in mine if "skipped" not in r), key=lambda r: r["seed"])
            trials[METHOD_NAMES[m]] = [r["steps_to_threshold"] for r in sel]
            curves[METHOD_NAMES[m]] = [{"end_steps": r["end_steps"], "successes": r["successes"]} for r in sel]
        stats: dict[str, Any] = {}
        for col, vals in trials.items():
            reached = [float(v) for v in vals if v is not None]
            stats[col] = {"n": len(vals), "never": sum(v is None for v in vals),
                          "mean": float(np.mean(reached)) if reached else None,
                          "std": float(np.std(reached, ddof=1)) if len(reached) > 1 else None}
        p_values = {}
        opts = [float(v) for v in trials.get("options", []) if v is not None]
        for base in ("dqn", "shared_weights"):
            if base in trials and "options" in trials:
                p = welch_p(opts, [float(v) for v in trials[base] if v is not None])
                p_values[f"options_vs_{base}"] = p
        expected = config.trials * len(config.methods)
        got = sum(len(v) for v in trials.values()) + sum(skipped.values())
        src_seed_quotients = [partitions[(row.source_key, s)] for s in config.trial_seeds()
                              if partitions and (row.source_key, s) in partitions]
        out.append({
            "key": k, "source": f"{row.source_pucks} {row.source}", "target": f"{row.target_pucks} {row.target}",
            "label": row.label, "trials": trials, "stats": stats, "p_values": p_values,
            "skipped_runs": {c: n for c, n in skipped.items() if n},
            "bold": {name: (p is not None and p < 0.1 and stats["options"]["mean"] is not None
                            and stats[name.split("_vs_")[1]]["mean"] is not None
                            and stats["options"]["mean"] < stats[name.split("_vs_")[1]]["mean"])
                     for name, p in p_values.items()},
            "thesis": None if row.thesis is None else {c: {"mean": m, "std": s} for c, (m, s) in row.thesis.items()},
            "status": "complete" if got == expected else f"in progress ({got} of {expected} runs)",
            "scale": config.scale(),
            "source_collection": (sources or {}).get(row.source_key),
            "source_quotients": [{k2: q[k2] for k2 in ("num_states", "num_blocks", "iterations", "stop_reason")}
                                 for q in src_seed_quotients],
            "curves": curves})
    return {"metric": "env steps until the goal is reached in >= 80% of a 50-episode window (null: never)",
            "p_value_test": "Welch's two-sided t-test of options against each baseline, on the trials that reached 80%",
            "rows": out}


def success_curve(end_steps: list[int], successes: list[bool], grid: np.ndarray, window: int = 50) -> np.ndarray:
    """Success rate over the last ``window`` episodes, read at each env step of ``grid``."""
    s = np.asarray(successes, dtype=float)
    if len(s) == 0:
        return np.zeros(len(grid))
    rate = np.array([s[max(0, i + 1 - window): i + 1].mean() for i in range(len(s))])
    idx = np.searchsorted(np.asarray(end_steps), grid, side="right") - 1
    return np.where(idx >= 0, rate[np.clip(idx, 0, None)], 0.0)


def plot_table(path: Path, config: TableConfig, summary: dict[str, Any]) -> Path:
    """One panel per row: mean success rate (50-episode window) against env steps, per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.results import save_figure

    rows = [r for r in summary["rows"] if any(r["trials"][c] for c in r["trials"])] or summary["rows"]
    n = len(rows)
    cols = min(4, n)
    fig, axes = plt.subplots((n + cols - 1) // cols, cols, figsize=(4 * cols, 3.2 * ((n + cols - 1) // cols)),
                             squeeze=False, sharey=True)
    grid = np.linspace(0, config.target_steps, 200)
    for ax, r in zip(axes.flat, rows):
        for col, runs in r["curves"].items():
            if not runs:
                continue
            ys = np.stack([success_curve(c["end_steps"], c["successes"], grid) for c in runs])
            ax.plot(grid, ys.mean(axis=0), label=f"{col} ({len(runs)})",
                    color=f"C{list(METHOD_NAMES.values()).index(col)}")
        ax.axhline(0.8, color="grey", linestyle=":", linewidth=1)
        ax.set_title(r["label"] + ("" if r["status"] == "complete" else " (in progress)"), fontsize=9)
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes[0][0].set_ylabel("success rate, last 50 episodes")
    axes[0][0].legend(fontsize=7)
    sc = config.scale()
    fig.suptitle(f"Table 4.1 transfer: {sc['resolution']} px, {sc['source_transitions']} source transitions, "
                 f"{sc['target_steps']} target steps, mean over trials", fontsize=9)
    return save_figure(fig, path)


def plot_cumulative_reward(path: Path, config: TableConfig, rows: list[dict[str, Any]]) -> Path:
    """Figure 4.2's layout: one panel per row, cumulative reward against episodes, mean over runs
    per method (each run cut to the episodes every run of the method has)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.results import save_figure

    fig, axes = plt.subplots(1, len(config.rows), figsize=(4.5 * len(config.rows), 3.4), squeeze=False)
    for ax, key in zip(axes[0], config.rows):
        for m in config.methods:
            runs = [np.cumsum(r["returns"]) for r in rows
                    if r["row"] == key and r["method"] == m and r.get("returns")]
            if not runs:
                continue
            n = min(len(c) for c in runs)
            ys = np.stack([c[:n] for c in runs])
            ax.plot(np.arange(1, n + 1), ys.mean(axis=0), label=f"{METHOD_NAMES[m]} ({len(runs)})",
                    color=f"C{list(METHOD_NAMES).index(m)}")
        ax.set_title(config.row(key).label, fontsize=9)
        ax.set_xlabel("episodes")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("cumulative reward")
    where = f"{config.grid_size} x {config.grid_size} grid" if config.is_grid else f"{config.resolution} px"
    fig.suptitle(f"Figure 4.2: {where}, {config.target_steps} steps per run, mean over runs", fontsize=9)
    return save_figure(fig, path)
