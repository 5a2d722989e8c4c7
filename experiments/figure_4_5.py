"""Thesis Figure 4.5: OPI's grid search over T_a x T_c in the continuous pucks world.

A sweep is a set of *cells* ``(task, seed, T_a, T_c, projection)``. Per ``(task, seed)`` three
things are shared by its cells and made once:

1. the *dataset* (Algorithm 2): the newest ``num_transitions`` transitions of an FC-DQN with the
   thesis preset trained ``collect_steps`` steps on the task, a declared ``scripted_fraction`` of
   its episodes played by the scripted solver (cached under ``OUT/datasets/``);
2. g's *reward fit*: OPI's first fit on the reward partition, which no threshold affects; every
   cell continues from a copy, with the same result as fitting it itself (cached);
3. the *references*: a random policy (floor) and the scripted solver (ceiling) on the very
   episodes the cells' quotient policies are evaluated on (a ledger record).

Every cell is then OPI with the cell's thresholds and the quotient policy's mean reward per
episode (max 10), one record of the ledger ``OUT/cells.jsonl``. The jobs run on the campaign
engine (:mod:`experiments.campaign`).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from envs.task_table import TaskSpec
from experiments.campaign import Artifact, CampaignError, CampaignRun, Job, Ledger, \
    checkpoint_path, fingerprint, fit_cache_beside, jsonable, make_runner, resolve, run_growing, whole_cost, \
    with_earlier_cost
from experiments.puck_campaign import SETTLED_G, SETTLED_SCRIPTED_EPSILON, PuckCampaignConfig
from sim.config_fields import OMIT_AT_DEFAULT

EXPERIMENT_NAME = "figure_4_5"
PROTOCOL = 2
"""Version of what a record means; 2: the campaign engine's records (references in the ledger)."""
LEDGER_FILE = "cells.jsonl"
"""The append-only ledger inside ``OUT``."""
REPORTED_CELLS = ("grid", "chosen")
"""Values of :attr:`SweepConfig.reported_cells`."""


@dataclass(frozen=True)
class SweepConfig(PuckCampaignConfig):
    """A Figure 4.5 grid search (defaults: the reported reduced scale)."""

    tasks: tuple[str, ...] = ("stack", "component", "stairs")
    """Task aliases or env ids (thesis Figure 4.4: stack, component, stairs)."""
    size_thresholds: tuple[int, ...] = (10, 50)
    """OPI state-action block size thresholds T_a (>= 0; thesis grid 10, 50, 100, 200)."""
    confidence_thresholds: tuple[float, ...] = (0.0, 0.9)
    """OPI prediction confidence thresholds T_c (in [0, 1]; thesis grid 0, 0.5, 0.9)."""
    min_block_areas: tuple[int, ...] = (1,)
    """Projections: 1 is the thesis's; n > 1 the robust projection that ignores blocks a state
    predicts on fewer than n actions (pixels), in OPI and in the quotient policy."""
    num_pucks: int | None = None
    """Pucks per task (None: the task's default, 3)."""
    resolution: int = 56
    """Height-map side R [px] (thesis 112; the 0.448 m table keeps its size: 8 mm a pixel at 56)."""
    eval_episodes: int = 50
    """Evaluation episodes per cell and per reference policy (thesis: 50)."""
    selection_seed: int | None = None
    """A seed run beside the reported ones whose cells alone choose the reported cell per task and
    projection (so the cell is not chosen on the seeds it is reported on); None: no such choice."""
    extra_policies: tuple[str, ...] = field(default=(), metadata={OMIT_AT_DEFAULT: True})
    """Beyond the thesis, a diagnostic: further quotient policies each cell also scores on its own
    evaluation episodes, through the same partition and g, each ``ACTING_RULE`` or
    ``ACTING_RULE/CONFIDENCE_RULE`` (``deepest/original``: T_c does not gate acting, as in the
    original's agent). Recorded beside the cell's reward (``extra_policies``); they enter neither
    its fingerprint nor the choice of cell."""
    agreement_states: int = field(default=0, metadata={OMIT_AT_DEFAULT: True})
    """Beyond the thesis, a diagnostic: with n > 0 each cell also scores its final partition against
    its task's exact partition on n fresh states of the task's episodes
    (:func:`experiments.agreement.cell_agreement`: refinement accuracy, homogeneity, completeness
    over pixel actions and abstract states; ``agreement`` in the record, its CPU seconds inside);
    it enters neither the cell's fingerprint nor the choice of cell. 0: off."""
    reported_cells: str = field(default="grid", metadata={OMIT_AT_DEFAULT: True})
    """Which cells the reported seeds run: ``grid`` (every cell) or ``chosen`` (per task and
    projection, the cell the selection seed chooses and its neighbours in T_a and in T_c, once the
    selection seed's grid of that task and projection is complete; the run goes on with them).
    ``chosen`` needs a selection seed; it changes no cell's result, so no fingerprint."""

    def check(self) -> None:
        super().check()
        if not self.tasks:
            raise CampaignError("no tasks given")
        for t in self.tasks:
            TaskSpec(t)  # raises UnknownTaskError naming t
        if not self.size_thresholds or not self.confidence_thresholds:
            raise CampaignError("the grid needs at least one size threshold and one confidence threshold")
        self.check_thresholds(self.size_thresholds, self.confidence_thresholds)
        if not self.min_block_areas:
            raise CampaignError("the grid needs at least one min_block_area (1: the thesis's projection)")
        for area in self.min_block_areas:
            if int(area) != area or area < 1:
                raise CampaignError(f"min_block_area must be an integer >= 1, got {area!r}")
        if self.eval_episodes < 1:
            raise CampaignError(f"eval_episodes must be >= 1, got {self.eval_episodes!r}")
        for spec in self.extra_policies:
            policy_variant(spec, self.acting_confidence_rule or self.confidence_rule)  # raises CampaignError naming spec
        if int(self.agreement_states) != self.agreement_states or self.agreement_states < 0:
            raise CampaignError(f"agreement_states must be an integer >= 0, got {self.agreement_states!r}")
        if self.reported_cells not in REPORTED_CELLS:
            raise CampaignError(f"reported_cells must be one of {', '.join(REPORTED_CELLS)}, "
                                f"got {self.reported_cells!r}")
        if self.reported_cells == "chosen" and self.selection_seed is None:
            raise CampaignError("reported_cells 'chosen' needs a selection_seed to choose the cells")
        if self.selection_seed is not None and self.selection_seed in self.seed_values():
            raise CampaignError(f"selection_seed {self.selection_seed} is also a reported seed "
                                f"({self.seed_values()[0]}..{self.seed_values()[-1]}); choose one outside them")

    def all_seeds(self) -> list[int]:
        """The selection seed (if any; it runs first, since it chooses), then the reported seeds."""
        return ([] if self.selection_seed is None else [self.selection_seed]) + self.seed_values()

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

    @classmethod
    def context(cls, **overrides: Any) -> SweepConfig:
        """Beyond the thesis: g = :data:`~experiments.puck_campaign.SETTLED_G` on the solver's own
        scripted episodes, the 2 x 2 grid T_a 100, 200 x T_c 0.5, 0.9, cells chosen on seed 100
        (``benchmarks/results/figure_4_5_context``)."""
        base = cls(**SETTLED_G, selection_seed=100, size_thresholds=(100, 200), confidence_thresholds=(0.5, 0.9))
        return dataclasses.replace(base, **overrides)

    @classmethod
    def settled_g(cls, **overrides: Any) -> SweepConfig:
        """:meth:`context` with scripted epsilon
        :data:`~experiments.puck_campaign.SETTLED_SCRIPTED_EPSILON`
        (``benchmarks/results/figure_4_5_scripted_epsilon``)."""
        return cls.context(scripted_epsilon=SETTLED_SCRIPTED_EPSILON, **overrides)

    # ---------------------------------------------------------------- derived
    def task_spec(self, task: str) -> TaskSpec:
        return self.spec(task, self.num_pucks)

    def dataset_fingerprint(self, task: str) -> str:
        """What a (task, seed) dataset depends on besides its seed."""
        return fingerprint({"task": self.task_spec(task).to_dict(), "collect": jsonable(self.collect_config()),
                            "threads": self.threads, "protocol": PROTOCOL})

    def reward_fit_fingerprint(self, task: str) -> str:
        """What g's first fit on a (task, seed) dataset depends on."""
        return fingerprint({"dataset": self.dataset_fingerprint(task), "classifier": self.classifier,
                            "train": jsonable(self.train_config())})

    def reference_fingerprint(self, task: str) -> str:
        """What the reference policies' scores for a (task, seed) depend on."""
        return fingerprint({"task": self.task_spec(task).to_dict(), "eval_episodes": self.eval_episodes})

    def cell_fingerprint(self, task: str) -> str:
        """What a cell's value depends on besides (seed, T_a, T_c, projection)."""
        return fingerprint({"reward_fit": self.reward_fit_fingerprint(task), "max_blocks": self.max_blocks,
                            "max_iterations": self.max_iterations, "eval_episodes": self.eval_episodes,
                            "confidence_rule": self.confidence_rule, "acting_rule": self.acting_rule,
                            **({"merge_confused": True} if self.merge_confused else {}),
                            **({"prior_correction": True} if self.prior_correction else {}),
                            **({"acting_confidence_rule": self.acting_confidence_rule}
                               if self.acting_confidence_rule else {})})

    def scale(self) -> dict[str, Any]:
        """The scale a result was produced at (reported beside every number)."""
        return {**self.world_scale(), "episodes": self.eval_episodes}

    def cells(self) -> list[CellKey]:
        """Every cell of the sweep's grid, task-major (with ``reported_cells='chosen'`` the reported
        seeds run a part of it: :func:`cells_to_run`)."""
        return [CellKey(TaskSpec(t).env_id, t, s, int(ta), float(tc), int(area)) for t in self.tasks
                for s in self.all_seeds() for area in self.min_block_areas for ta in self.size_thresholds
                for tc in self.confidence_thresholds]

    def cell_count(self) -> int:
        """Cells a finished sweep holds: the grid on every seed; with ``reported_cells='chosen'`` the
        selection seed's grid and, on each reported seed, per task and projection the chosen cell's
        neighbourhood (counted at the grid's largest: exact on a 2 x 2 grid, a bound otherwise)."""
        if self.reported_cells == "grid":
            return len(self.cells())
        grid = len(self.size_thresholds) * len(self.confidence_thresholds)
        largest = max(len(self.grid_neighbours(ta, tc)) for ta in self.size_thresholds
                      for tc in self.confidence_thresholds)
        per_seed = len(self.tasks) * len(self.min_block_areas)
        return per_seed * (grid + largest * len(self.seed_values()))

    def grid_neighbours(self, size_threshold: int, confidence_threshold: float) -> list[tuple[int, float]]:
        """The cell ``(T_a, T_c)`` and its neighbours in the grid (the next T_a on either side at
        this T_c, the next T_c on either side at this T_a), in grid order."""
        tas = sorted(int(t) for t in self.size_thresholds)
        tcs = sorted(float(t) for t in self.confidence_thresholds)
        i, j = tas.index(int(size_threshold)), tcs.index(float(confidence_threshold))
        near = {(tas[a], tcs[j]) for a in (i - 1, i, i + 1) if 0 <= a < len(tas)}
        near |= {(tas[i], tcs[b]) for b in (j - 1, j + 1) if 0 <= b < len(tcs)}
        return [(int(ta), float(tc)) for ta in self.size_thresholds for tc in self.confidence_thresholds
                if (int(ta), float(tc)) in near]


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

    @property
    def key(self) -> str:
        return (f"cell/{_pair(self.env_id, self.seed)}/ta{self.size_threshold}/tc{self.confidence_threshold:g}"
                f"/area{self.min_block_area}")


def policy_variant(spec: str, confidence_rule: str) -> tuple[str, str]:
    """``(acting_rule, acting_confidence_rule)`` of an :attr:`SweepConfig.extra_policies` entry
    (``ACTING_RULE``, acting by ``confidence_rule``, the sweep's, or ``ACTING_RULE/CONFIDENCE_RULE``;
    the partition's projection keeps the sweep's rule either way)."""
    from abstraction.opi import CONFIDENCE_RULES
    from abstraction.quotient import ACTING_RULES

    acting, _, rule = str(spec).partition("/")
    rule = rule or confidence_rule
    if acting not in ACTING_RULES or rule not in CONFIDENCE_RULES:
        raise CampaignError(f"extra policy {spec!r} is not ACTING_RULE[/CONFIDENCE_RULE] with an acting rule "
                            f"of {', '.join(ACTING_RULES)} and a confidence rule of {', '.join(CONFIDENCE_RULES)}")
    return acting, rule


def choose_cell(rewards: list[tuple[Any, float]]) -> Any:
    """The cell the selection seed chooses: the highest reward, ties to the first in grid order
    (``rewards``: ``(cell, selection seed's reward)`` in grid order); None when empty."""
    return max(rewards, key=lambda item: item[1])[0] if rewards else None


def selection_choices(config: SweepConfig, out: Path) -> dict[tuple[str, int], CellKey | None]:
    """Per (task, projection): the selection seed's chosen cell, or None while the ledger lacks
    some of that seed's cells of the task and projection (the choice waits for them)."""
    selection = [c for c in config.cells() if c.seed == config.selection_seed]
    records = ledger(config, out).finished({c.key: config.cell_fingerprint(c.task) for c in selection})
    choices: dict[tuple[str, int], CellKey | None] = {}
    for task in config.tasks:
        for area in config.min_block_areas:
            grid = [c for c in selection if c.task == task and c.min_block_area == int(area)]
            complete = all(c.key in records for c in grid)
            choices[(task, int(area))] = (choose_cell([(c, float(records[c.key]["mean_reward"])) for c in grid])
                                          if complete else None)
    return choices


def cells_to_run(config: SweepConfig, out: Path) -> list[CellKey]:
    """The cells a run makes now, task-major: the whole grid; or, with ``reported_cells='chosen'``,
    the selection seed's grid and, per (task, projection) whose selection grid the ledger holds in
    full, the chosen cell and its :meth:`~SweepConfig.grid_neighbours` on the reported seeds."""
    cells = config.cells()
    if config.reported_cells == "grid":
        return cells
    keep = {(task, area, ta, tc) for (task, area), pick in selection_choices(config, out).items() if pick is not None
            for ta, tc in config.grid_neighbours(pick.size_threshold, pick.confidence_threshold)}
    return [c for c in cells if c.seed == config.selection_seed
            or (c.task, c.min_block_area, c.size_threshold, c.confidence_threshold) in keep]


def waiting_cells(config: SweepConfig, out: Path) -> list[str]:
    """What the reported seeds wait for with ``reported_cells='chosen'`` (for ``--plan``): one line
    per (task, projection) whose selection seed has not chosen yet."""
    if config.reported_cells == "grid":
        return []
    return [f"{task} area {area}: the reported seeds' cells wait for the selection seed {config.selection_seed}'s "
            f"{len(config.size_thresholds) * len(config.confidence_thresholds)} cells to choose"
            for (task, area), pick in selection_choices(config, out).items() if pick is None]


def _pair(env_id: str, seed: int) -> str:
    return f"{env_id.split('/')[-1]}/s{seed}"


# ---------------------------------------------------------------------------------- jobs
def collect_job(config: SweepConfig, task: str, seed: int, checkpoint: Path | None = None) -> dict[str, Any]:
    """Algorithm 2 for (task, seed): its newest transitions and a summary of the run.

    The collection checkpoints to ``checkpoint`` (None: not at all) every ``checkpoint_interval``
    env steps and resumes from it with the uninterrupted run's values (the file is removed once
    they are made); a resumed summary says ``resumed`` and its ``wall_s`` / ``core_s`` count the
    earlier sessions' part as the checkpoint kept it (:func:`~experiments.campaign.whole_cost`)."""
    from abstraction.compute import set_threads
    from experiments.pipeline import collect_resumable

    t0, cpu0 = time.perf_counter(), time.process_time()
    set_threads(config.threads)
    env = config.task_spec(task).make()
    res, resumed = collect_resumable(env, config.collect_config(), seed=seed, checkpoint=checkpoint)
    env.close()
    summary = {k: v for k, v in res.summary.items() if k != "curve"}
    cost = whole_cost(t0, cpu0, resumed, res.agent.spent_before)
    return with_earlier_cost({"dataset": res.transitions, "summary": {**summary, **cost}},
                             res.agent.spent_before if resumed else None)


def reward_fit_job(config: SweepConfig, task: str, seed: int, checkpoint: Path | None,
                   data: Any) -> dict[str, Any]:
    """g fitted on the dataset's reward partition (OPI's first fit, which no threshold affects).

    The fit saves its progress beside ``checkpoint`` every minute and a stopped one resumes there
    (None: no saving), so a session that ends part-way through a thesis-length fit loses at most a
    minute of it. A fit resumed there hands its earlier sessions' part to the cost log
    (:data:`~experiments.campaign.EARLIER_COST`)."""
    from abstraction.classifiers.fit_checkpoint import remove_fit_progress
    from abstraction.compute import set_threads
    from abstraction.opi import OPIConfig, fit_on_rewards
    from experiments.pipeline import make_classifier
    from sim.seeding import seed_everything

    set_threads(config.threads)
    env = config.task_spec(task).make()
    seed_everything(seed)
    classifier = make_classifier(env, config.train_config(), kind=config.classifier)
    env.close()
    opi = OPIConfig(max_blocks=config.max_blocks, seed=seed)
    if checkpoint is None:
        return {"reward_fit": fit_on_rewards(resolve(data), classifier, opi)}
    with classifier.resumable_fits(checkpoint):
        classifier = fit_on_rewards(resolve(data), classifier, opi)
    remove_fit_progress(checkpoint)
    report = getattr(classifier, "train_report", None)
    earlier = None if report is None or report.reused else {"wall_s": report.earlier_seconds,
                                                            "core_s": report.earlier_core_seconds}
    return with_earlier_cost({"reward_fit": classifier}, earlier)


def reference_job(config: SweepConfig, task: str, seed: int) -> dict[str, Any]:
    """The random policy and the scripted solver on the cells' evaluation episodes."""
    from agents.reference import REFERENCE_POLICIES, evaluate_reference

    env = config.task_spec(task).make()
    row: dict[str, Any] = {"kind": "reference", "env_id": TaskSpec(task).env_id, "task": task, "seed": seed}
    for policy in REFERENCE_POLICIES:
        log = evaluate_reference(env, policy, episodes=config.eval_episodes, seed=seed)
        row[policy] = {"mean_reward": log.mean_reward, "success_rate": log.success_rate,
                       "mean_length": log.mean_length}
    env.close()
    return row


def cell_job(config: SweepConfig, cell: CellKey, checkpoint: Path | None, data: Any,
             reward_fit: Any) -> dict[str, Any]:
    """OPI with the cell's thresholds, continuing from g's reward fit, and the quotient policy's
    evaluation: the cell's record. OPI checkpoints to ``checkpoint`` (None: not at all) after every
    fit and resumes there; ``core_s`` and ``wall_s`` then count the earlier sessions' OPI too. A
    fit of g another cell of the dataset already made comes from the campaign's fit cache
    (:func:`~experiments.campaign.fit_cache_beside`); the record counts it in ``reused_fits``.
    Each of ``config.extra_policies`` then plays the same episodes through the same partition and g
    (``extra_policies`` in the record, their CPU time in ``extra_policies_core_s``), and with
    ``config.agreement_states`` the final partition is scored against the task's exact one
    (``agreement``)."""
    from abstraction.compute import set_threads
    from abstraction.opi import OPIConfig
    from agents.quotient_agent import evaluate_quotient_agent
    from experiments.pipeline import PartitionConfig, lockstep_copies, partition

    t0, cpu0 = time.perf_counter(), time.process_time()
    set_threads(config.threads)
    data = resolve(data)
    env = config.task_spec(cell.task).make()
    pc = PartitionConfig(
        opi=OPIConfig(size_threshold=cell.size_threshold, confidence_threshold=cell.confidence_threshold,
                      max_blocks=config.max_blocks, max_iterations=config.max_iterations,
                      min_block_area=cell.min_block_area, confidence_rule=config.confidence_rule,
                      merge_confused=config.merge_confused, prior_correction=config.prior_correction),
        train=config.train_config(), eval_episodes=config.eval_episodes, precision=config.precision,
        acting_rule=config.acting_rule, acting_confidence_rule=config.acting_confidence_rule)
    res = partition(data, env, pc, seed=cell.seed, reward_fit=resolve(reward_fit), checkpoint_path=checkpoint,
                    fit_cache=fit_cache_beside(checkpoint))
    extras, extras_cpu0 = {}, time.process_time()
    copies = lockstep_copies(env, pc.eval_lockstep) if config.extra_policies else None
    for spec in config.extra_policies:
        acting, rule = policy_variant(spec, config.acting_confidence_rule or config.confidence_rule)
        agent = dataclasses.replace(res.agent, acting_rule=acting, acting_confidence_rule=rule)
        log = evaluate_quotient_agent(agent, env, episodes=config.eval_episodes, seed=cell.seed, lockstep_envs=copies)
        extras[spec] = {"mean_reward": log.mean_reward, "success_rate": log.success_rate,
                        "mean_length": log.mean_length}
    extras_core_s = time.process_time() - extras_cpu0
    for copy in copies or ():
        copy.close()
    agreement = None
    if config.agreement_states:
        from experiments.agreement import cell_agreement

        a = res.agent
        agreement = cell_agreement(env, a.classifier, a.quotient, confidence_threshold=a.confidence_threshold,
                                   min_block_area=a.min_block_area, confidence_rule=a.confidence_rule,
                                   states=config.agreement_states, seed=cell.seed)
    env.close()
    q = res.summary["quotient"]
    ev = res.evaluation
    report = getattr(res.opi.classifier, "train_report", None)
    return {"kind": "cell", **dataclasses.asdict(cell),
            "mean_reward": ev.mean_reward, "success_rate": ev.success_rate, "mean_length": ev.mean_length,
            "num_sa_blocks": q["num_blocks"], "num_state_blocks": q["num_states"],
            "iterations": q["iterations"], "stop_reason": q["stop_reason"],
            "num_transitions": len(data), "goal_transitions": int(np.asarray(data.dones).sum()),
            "g_balanced_accuracy": None if report is None else float(report.best_balanced_accuracy),
            "g_last_fit_core_s": _core_seconds(report), "g_fits": res.opi.fits, "reused_fits": res.opi.reused_fits,
            **({"extra_policies": extras, "extra_policies_core_s": extras_core_s} if extras else {}),
            **({"agreement": agreement} if agreement is not None else {}),
            "wall_s": time.perf_counter() - t0 + res.opi.earlier_wall_seconds,
            "core_s": time.process_time() - cpu0 + res.opi.earlier_core_seconds}


def _core_seconds(report: Any) -> float | None:
    """A fit's CPU seconds from its TrainReport (None where unknown: no report, or one pickled
    before they were kept)."""
    value = getattr(report, "core_seconds", None)
    return None if value is None or value != value else float(value)


# ---------------------------------------------------------------------------------- stages
def dataset_stem(out: Path, config: SweepConfig, task: str, seed: int) -> Path:
    name = TaskSpec(task).env_id.split("/")[-1]
    return Path(out) / "datasets" / f"{name}_s{seed}_{config.dataset_fingerprint(task)}"


def reward_fit_path(out: Path, config: SweepConfig, task: str, seed: int) -> Path:
    """Where the campaign in ``out`` keeps g's reward fit of a (task, seed) dataset."""
    stem = dataset_stem(out, config, task, seed)
    return stem.with_name(f"{stem.name.rsplit('_', 1)[0]}_{config.reward_fit_fingerprint(task)}_g0.pkl")


def jobs(config: SweepConfig, out: Path) -> list[Job]:
    """The sweep's stage graph, seed-major (an interrupted campaign has every task at its first
    seeds; the selection seed first): per (task, seed) the dataset, g's reward fit, the references, then the cells."""
    out = Path(out)

    def cached(path: Path, codec: str = "pickle") -> Artifact:
        return Artifact.in_folder(out, path.relative_to(out), codec, config.reuse_from)

    by_pair: dict[tuple[str, int], list[CellKey]] = {}
    for cell in cells_to_run(config, out):
        by_pair.setdefault((cell.task, cell.seed), []).append(cell)
    graph: list[Job] = []
    for seed in config.all_seeds():
        for task in config.tasks:
            pair = _pair(TaskSpec(task).env_id, seed)
            stem = dataset_stem(out, config, task, seed)
            dataset, fit = f"dataset/{pair}", f"reward_fit/{pair}"
            collect_checkpoint = checkpoint_path(out, dataset, config.dataset_fingerprint(task), ".pt")
            graph.append(Job(dataset, collect_job, (config, task, seed, collect_checkpoint), outputs={
                "dataset": cached(stem.with_suffix(".npz"), "transitions"),
                "summary": cached(stem.with_suffix(".json"), "json")}))
            fit_checkpoint = checkpoint_path(out, fit, config.reward_fit_fingerprint(task), ".fit")
            graph.append(Job(fit, reward_fit_job, (config, task, seed, fit_checkpoint), needs=(f"{dataset}:dataset",),
                             outputs={"reward_fit": cached(reward_fit_path(out, config, task, seed))}))
            graph.append(Job(f"reference/{pair}", reference_job, (config, task, seed),
                             fingerprint=config.reference_fingerprint(task)))
            for cell in by_pair.get((task, seed), ()):
                checkpoint = checkpoint_path(out, cell.key, config.cell_fingerprint(task), ".opi")
                graph.append(Job(cell.key, cell_job, (config, cell, checkpoint), needs=(f"{dataset}:dataset", fit),
                                 fingerprint=config.cell_fingerprint(task)))
    return graph


@dataclass
class SweepStats:
    """What a call of :func:`run_sweep` did."""

    total_cells: int
    """Cells of the sweep."""
    skipped: int
    """Cells already in the ledger."""
    new: int
    """Cells computed by this call."""
    collections: int
    """Datasets collected by this call (the others came from the cache or were not needed)."""
    wall_s: float
    """Wall time of this call."""
    rows: list[dict[str, Any]]
    """All finished cells of the sweep (old and new)."""
    references: list[dict[str, Any]]
    """Reference-policy records of the sweep's (task, seed) pairs (old and new)."""
    collect_summaries: dict[tuple[str, int], dict[str, Any]]
    """Summary of each (env id, seed) dataset's collection."""


def ledger(config: SweepConfig, out: Path) -> Ledger:
    return Ledger.in_folder(out, LEDGER_FILE, config, experiment=EXPERIMENT_NAME, protocol=PROTOCOL)


def finished_cells(config: SweepConfig, out: Path) -> int:
    """How many of the sweep's cells the ledger already holds."""
    keys = {c.key: config.cell_fingerprint(c.task) for c in config.cells()}
    return len(ledger(config, out).finished(keys))


def run_sweep(config: SweepConfig, out: Path, *, on_cell: Any = None) -> SweepStats:
    """Run the missing cells of ``config`` (and what they need), appending each as it finishes."""
    out = Path(out)
    run: CampaignRun = run_growing(lambda: jobs(config, out), make_runner=lambda: make_runner(config),
                                   ledger=ledger(config, out), ship_values=bool(config.ray_address),
                                   run_nothing=config.report_only, only=config.only,
                                   wait_for_held=not config.leave_held_jobs,
                                   on_record=None if on_cell is None else
                                   (lambda r: on_cell(r) if r.get("kind") == "cell" else None))
    graph = jobs(config, out)
    summaries: dict[tuple[str, int], dict[str, Any]] = {}
    for job in graph:
        if job.key.startswith("dataset/") and job.outputs["summary"].exists():
            task, seed = job.args[1], job.args[2]
            summaries[(TaskSpec(task).env_id, seed)] = job.outputs["summary"].load()
    for job in graph:  # the shared reward fit's cost, from the fit itself (OPI refits its copies)
        pair = (TaskSpec(job.args[1]).env_id, job.args[2]) if job.key.startswith("reward_fit/") else None
        if pair in summaries and job.outputs["reward_fit"].exists():
            fit = job.outputs["reward_fit"].load()
            summaries[pair]["reward_fit_core_s"] = _core_seconds(getattr(fit, "train_report", None))
    new = sum(k.startswith("cell/") for k in run.new_keys)
    total = config.cell_count()
    done = sum(k.startswith("cell/") for k in run.records)
    return SweepStats(total, done - new, new, sum(k.startswith("dataset/") for k in run.ran), run.wall_s,
                      [r for r in run.records.values() if r.get("kind") == "cell"],
                      [r for r in run.records.values() if r.get("kind") == "reference"], summaries)

