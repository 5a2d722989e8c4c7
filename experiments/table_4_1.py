"""Thesis Table 4.1 (and Figure 4.2 in the grid world): options transfer against two DQN baselines.

A *row* is a (source task, target task) pair; a *trial* of a row runs each method of
:data:`agents.transfer.METHODS` on the target task with trial seed ``seed + i`` and records the
env steps until the goal is reached in at least 80% of a 50-episode window (``None``: never).

Work shared by trials and rows is made once and cached under ``OUT/sources/``:

* per source task, its *dataset* (Algorithm 2, collected with the campaign's ``seed``, as the
  original collected one dataset per source task for all trials) and the source DQN's *weights*
  (the shared-weights baseline);
* per (source task, trial), the source *partition*: OPI on that dataset with the trial's seed
  (g and the quotient MDP the options are made of), shared by every row with that source.

Each (row, trial, method) is one record of the ledger ``OUT/trials.jsonl``. A DQN from scratch
needs neither, so it starts at once; the engine (:mod:`experiments.campaign`) runs the rest as
their sources and partitions appear.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from agents.transfer import ALL_METHODS, OPTION_METHODS
from experiments.campaign import Artifact, CampaignError, CampaignRun, Job, Ledger, checkpoint_path, \
    fingerprint, fit_cache_beside, jsonable, make_runner, resolve, run_jobs, whole_cost, with_earlier_cost
from experiments.puck_campaign import SETTLED_G, SETTLED_SCRIPTED_EPSILON, PuckCampaignConfig
from sim.config_fields import OMIT_AT_DEFAULT

EXPERIMENT_NAME = "table_4_1"
PROTOCOL = 3
"""Version of what a record means; 2: the thesis's ten rows on the campaign engine; 3: the
original's transfer protocol (redundant source puck, epsilon over 10k and beta over 400k,
option places kept out of the DQN's replay, runs stopped at their first 80% window)."""
LEDGER_FILE = "trials.jsonl"
"""The append-only ledger inside ``OUT``."""

METHOD_NAMES = {"options": "options", "dqn": "dqn", "dqn_shared_weights": "shared_weights",
                "goal_option": "goal_option"}
"""Method id (agents.transfer) -> the column name of ``table_4_1.json``."""
BASELINE_METHODS = ("dqn", "dqn_shared_weights")
"""The methods options are compared with (thesis Table 4.1's baseline columns)."""


@dataclass(frozen=True)
class TransferRow:
    """One row of Table 4.1: transfer from a source task to a target task."""

    source: str
    """Source goal kind (stack, two_stacks, component, stairs)."""
    source_pucks: int
    """Pucks in the source task."""
    target: str
    """Target goal kind."""
    target_pucks: int
    """Pucks in the target task."""
    label: str
    """The row's wording in the thesis."""
    thesis: dict[str, tuple[float, float] | None]
    """The thesis's mean and std of steps to 80% per column (None: the agent never got there)."""
    bold: tuple[str, ...] = ()
    """Columns the thesis prints bold (Welch's t-test, p < 0.1)."""

    @property
    def key(self) -> str:
        return f"{self.source}{self.source_pucks}-{self.target}{self.target_pucks}"

    @property
    def source_key(self) -> str:
        return f"{self.source}{self.source_pucks}"


def _row(source: str, sp: int, target: str, tp: int, label: str, options: tuple[float, float],
         dqn: tuple[float, float] | None, shared: tuple[float, float], bold: bool = False) -> TransferRow:
    return TransferRow(source, sp, target, tp, label, {"options": options, "dqn": dqn, "shared_weights": shared},
                       ("options",) if bold else ())


TABLE_4_1: tuple[TransferRow, ...] = (
    _row("stack", 2, "stack", 3, "2 puck stack to 3 puck stack", (2558, 910), (5335, 1540), (10174, 5855), True),
    _row("stack", 3, "two_stacks", 4, "3 puck stack to 2 and 2 puck stack", (2382, 432), None, (3512, 518)),
    _row("stack", 2, "stairs", 3, "2 puck stack to stairs from 3 pucks", (2444, 487), (4061, 1382), (4958, 3514), True),
    _row("stack", 3, "stairs", 3, "3 puck stack to stairs from 3 pucks", (1952, 606), (4061, 1382), (5303, 3609), True),
    _row("stack", 2, "component", 3, "2 puck stack to 3 puck component", (2781, 605), (3394, 999), (6641, 5582)),
    _row("stairs", 3, "stack", 3, "stairs from 3 pucks to 3 puck stack", (3947, 873), (5335, 1540), (6563, 4299)),
    _row("stairs", 3, "two_stacks", 4, "stairs from 3 pucks to 2 and 2 puck stacks", (5552, 3778), None,
         (5008, 1998)),
    _row("stairs", 3, "component", 3, "stairs from 3 pucks to 3 puck component", (3996, 2693), (3394, 999),
         (4856, 3600)),
    _row("component", 3, "stack", 3, "3 puck component to 3 puck stack", (3729, 742), (5335, 1540), (8540, 4908),
         True),
    _row("component", 3, "stairs", 3, "3 puck component to stairs from 3 pucks", (3310, 627), (4061, 1382),
         (2918, 328)),
)
"""The thesis's ten rows, in its order and wording, with its thirty values (mean +- std over 10
trials of env steps to 80% success; ``-``, here None, where the agent never got there) and its
bold cells (``../shared/seeds``, Table 4.1)."""

ROWS = {r.key: r for r in TABLE_4_1}
"""Row key (``stack2-stack3``) -> row."""

BOLD_FIRST = tuple(r.key for r in TABLE_4_1 if r.bold) + tuple(r.key for r in TABLE_4_1 if not r.bold)
"""The ten row keys, the thesis's bold rows first (each group in the thesis's order): the order
a campaign that must settle the bold rows before the others runs them in."""


@dataclass(frozen=True)
class TableConfig(PuckCampaignConfig):
    """A Table 4.1 (or, with ``grid_size``, Figure 4.2) campaign; defaults: the reported reduced scale."""

    rows: tuple[str, ...] = tuple(r.key for r in TABLE_4_1)
    """Row keys to run, in priority order (see ROWS)."""
    methods: tuple[str, ...] = ("options", "dqn", "dqn_shared_weights")
    """Methods to run (agents.transfer: options, dqn, dqn_shared_weights, goal_option)."""
    size_threshold: int = 200
    """OPI T_a of the source partitions."""
    confidence_threshold: float = 0.9
    """OPI T_c of the source partitions (and of the options' projections)."""
    target_steps: int = 30_000
    """Env-step budget per method on the target task (a run stops earlier at its first 80% window)."""
    target_episodes: int | None = None
    """Episode budget per method on the target task (thesis Figure 4.2: 1000); None: target_steps
    alone; with both, a run ends at whichever comes first."""
    target_exploration_steps: int = 10_000
    """Steps over which the target DQN's epsilon falls to 0.1 (the original: 0.025 of 400k)."""
    target_beta_anneal_steps: int = 400_000
    """Steps over which the target DQN's replay beta rises to 1 (the original: its 400k max steps,
    so near 0.4 throughout; the run's length here anneals it within the run)."""
    source_extra_pucks: int = 1
    """Redundant pucks on the table of a 2-puck source (the original's --num-redundant-pucks 1:
    3 pucks, goal a stack of 2); 0: the source has only its goal's pucks."""
    option_place_steps: str = "skip"
    """Option place steps in the options agent's DQN replay: skip (the original: it learns from
    option picks only) or learn (as ordinary actions)."""
    stop_at_threshold: bool = True
    """Stop each run at its first 80% window (the metric); False runs the whole budget."""
    source_collect_episodes: tuple[tuple[str, int], ...] = field(default=(), metadata={OMIT_AT_DEFAULT: True})
    """Episode budgets of particular sources, as (source key, episodes) pairs such as
    ``(("stack3", 1500),)`` (thesis Figure 4.2b); other sources keep ``collect_episodes``."""
    option_kind: str = "state"
    """Options: state (one per abstract state, reaching it within 10 steps: the thesis's text) or
    block (one per state-action block, planning toward its next state and ending once it is
    executed, uncapped: the original code)."""
    agreement_states: int = field(default=0, metadata={OMIT_AT_DEFAULT: True})
    """Beyond the thesis, a diagnostic: with n > 0 every option trial also scores its source
    partition against the source task's exact partition on n fresh states of the source's episodes
    and n of the target's (:func:`experiments.agreement.partition_agreement`, as
    ``benchmarks/partition_agreement.py`` does; ``source_agreement`` in the record, about half a
    core-minute at 112 px); it enters no fingerprint. 0: off."""

    baselines_from: tuple[tuple[str, str], ...] = field(default=(), metadata={OMIT_AT_DEFAULT: True})
    """Report only: (preset, folder) pairs, such as ``(("reported", "benchmarks/results/table_4_1"),)``,
    whose ledgers give the baseline columns (:data:`BASELINE_METHODS`) this campaign does not
    run itself, each record checked against the fingerprint that preset's campaign gives it (so
    the settled-g options can face the reported campaign's shared weights); the report names
    each borrowed column's folder. It enters no fingerprint and runs nothing."""

    def check(self) -> None:
        super().check()
        for entry in self.baselines_from:
            if len(entry) != 2 or not all(isinstance(v, str) and v for v in entry):
                raise CampaignError(f"baselines_from entries must be (preset, folder) pairs, got {entry!r}")
            if entry[0] not in PRESETS:
                raise CampaignError(f"baselines_from: unknown preset {entry[0]!r}; expected one of {', '.join(PRESETS)}")
        if not self.rows:
            raise CampaignError("no rows given")
        for r in self.rows:
            if r not in ROWS:
                raise CampaignError(f"unknown row {r!r}; expected one of {', '.join(ROWS)}")
        for m in self.methods:
            if m not in ALL_METHODS:
                raise CampaignError(f"unknown method {m!r}; expected one of {', '.join(ALL_METHODS)}")
        for name in ("target_steps", "target_exploration_steps", "target_beta_anneal_steps"):
            if getattr(self, name) < 1:
                raise CampaignError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if self.target_episodes is not None and self.target_episodes < 1:
            raise CampaignError(f"target_episodes must be >= 1 or None, got {self.target_episodes!r}")
        if self.source_extra_pucks < 0:
            raise CampaignError(f"source_extra_pucks must be >= 0, got {self.source_extra_pucks!r}")
        if self.option_place_steps not in ("skip", "learn"):
            raise CampaignError(f"option_place_steps must be skip or learn, got {self.option_place_steps!r}")
        sources = {r.source_key for r in TABLE_4_1}
        for entry in self.source_collect_episodes:
            if len(entry) != 2 or entry[0] not in sources or int(entry[1]) != entry[1] or entry[1] < 1:
                raise CampaignError(f"source_collect_episodes entries must be (source key of {', '.join(sorted(sources))}, "
                                    f"episodes >= 1), got {entry!r}")
        if self.option_kind not in ("state", "block"):
            raise CampaignError(f"option_kind must be state or block, got {self.option_kind!r}")
        if int(self.agreement_states) != self.agreement_states or self.agreement_states < 0:
            raise CampaignError(f"agreement_states must be an integer >= 0, got {self.agreement_states!r}")
        self.check_thresholds((self.size_threshold,), (self.confidence_threshold,))

    @classmethod
    def tiny(cls, **overrides: Any) -> TableConfig:
        """Seconds-long settings for tests: one row, one trial, tiny budgets."""
        base = cls(rows=("stack2-stack3",), seeds=1, resolution=32, collect_steps=120, num_transitions=120,
                   train_steps=6, size_threshold=2, confidence_threshold=0.0, max_iterations=2,
                   target_steps=80, workers=0)
        return dataclasses.replace(base, **overrides)

    @classmethod
    def full(cls, **overrides: Any) -> TableConfig:
        """Thesis scale: 10 trials, 112 px, 40k-step sources keeping 20k transitions, no scripted
        episodes, 1500 DRN steps, a 30k-step budget per method (the original's 3-puck sources ran
        800k steps: add ``collect_steps=800_000, collect_exploration_steps=40_000``)."""
        base = cls(seeds=10, collect_steps=40_000, num_transitions=20_000, scripted_fraction=0.0,
                   train_steps=1500)
        return dataclasses.replace(base, **overrides)

    @classmethod
    def settled_g(cls, **overrides: Any) -> TableConfig:
        """Beyond the thesis: the options' g as Figure 4.5 settled it
        (:data:`~experiments.puck_campaign.SETTLED_G` on sources collected with scripted epsilon
        :data:`~experiments.puck_campaign.SETTLED_SCRIPTED_EPSILON`), the ten rows with the four
        bold ones first (:data:`BOLD_FIRST`), options and the DQN from scratch
        (``benchmarks/results/table_4_1_settled_g``, which reuses the main campaign's DQN runs with
        ``--reuse-from``)."""
        base = cls(**SETTLED_G, scripted_epsilon=SETTLED_SCRIPTED_EPSILON, methods=("options", "dqn"),
                   rows=BOLD_FIRST)
        return dataclasses.replace(base, **overrides)

    @classmethod
    def figure_4_2(cls, **overrides: Any) -> TableConfig:
        """Thesis Figure 4.2 in the 4 x 4 grid world: (a) 2 -> 3 stack, (b) 3 stack -> 2 + 2
        stacks; 20 runs of options, the goal option alone, DQN and shared weights. As the
        thesis's 4.1: every task runs for 1000 episodes (at most 20 steps each), epsilon 1 -> 0.1
        over 5000 steps, the newest 10k transitions as OPI's dataset, pure DQN experience, T_a =
        T_c = 0, no redundant puck; whole runs (cumulative reward), not stopped at 80%. Panel
        (b)'s source, the 3-stack, runs its caption's 1500 episodes, so 30k steps bound the
        sources (20k the target runs); the DQNs' replays hold the thesis's 10k transitions. The
        grid DQNs' Adam runs on torch's fused kernel (``fused_adam``: the same rule, about 1.2x
        the updates per core-second)."""
        base = cls(grid_size=4, rows=("stack2-stack3", "stack3-two_stacks4"), seeds=20,
                   methods=("options", "goal_option", "dqn", "dqn_shared_weights"), target_steps=20_000,
                   target_episodes=1000, collect_steps=30_000, collect_episodes=1000, collect_exploration_steps=5000,
                   source_collect_episodes=(("stack3", 1500),), replay_capacity=10_000,
                   num_transitions=10_000, scripted_fraction=0.0, size_threshold=0,
                   confidence_threshold=0.0, target_exploration_steps=5000, source_extra_pucks=0,
                   stop_at_threshold=False, fused_adam=True)
        return dataclasses.replace(base, **overrides)

    # ---------------------------------------------------------------- derived
    def row(self, key: str) -> TransferRow:
        return ROWS[key]

    def partition_config(self) -> Any:
        from abstraction.opi import OPIConfig
        from experiments.pipeline import PartitionConfig

        return PartitionConfig(
            opi=OPIConfig(size_threshold=self.size_threshold, confidence_threshold=self.confidence_threshold,
                          max_blocks=self.max_blocks, max_iterations=self.max_iterations,
                          confidence_rule=self.confidence_rule, merge_confused=self.merge_confused,
                          prior_correction=self.prior_correction),
            train=self.train_config(), precision=self.precision)

    def source_spec(self, row: TransferRow) -> Any:
        """The source task's env: a 2-puck source gets ``source_extra_pucks`` redundant pucks."""
        if row.source_pucks == 2 and self.source_extra_pucks:
            return dataclasses.replace(self.spec(row.source, row.source_pucks + self.source_extra_pucks),
                                       goal_size=row.source_pucks)
        return self.spec(row.source, row.source_pucks)

    def transfer_config(self) -> Any:
        from agents.transfer import TransferConfig

        config = TransferConfig.thesis(self.is_grid, self.target_steps, exploration_steps=self.target_exploration_steps,
                                       beta_anneal_steps=self.target_beta_anneal_steps,
                                       option_place_steps=self.option_place_steps,
                                       stop_at_threshold=self.stop_at_threshold, option_kind=self.option_kind,
                                       episodes=self.target_episodes)
        return dataclasses.replace(config, dqn=dataclasses.replace(config.dqn, **self.dqn_overrides()))

    def source_collect_config(self, row: TransferRow) -> Any:
        """The collection of ``row``'s source: :meth:`collect_config` with the source's episode
        budget where ``source_collect_episodes`` names it."""
        return self.collect_config(dict(self.source_collect_episodes).get(row.source_key))

    def source_fingerprint(self, row: TransferRow) -> str:
        return fingerprint({"source": self.source_spec(row).to_dict(), "seed": self.seed,
                            "collect": jsonable(self.source_collect_config(row)), "threads": self.threads,
                            "protocol": PROTOCOL})

    def partition_fingerprint(self, row: TransferRow) -> str:
        return fingerprint({"source": self.source_fingerprint(row), "classifier": self.classifier,
                            "partition": jsonable(self.partition_config())})

    def trial_fingerprint(self, trial: TrialKey) -> str:
        """What a run's value depends on besides its seed and method: the target task and the
        target training, plus the source partition (option methods) or the source DQN (shared
        weights); a DQN from scratch depends on neither, so a change to g leaves it valid."""
        row = self.row(trial.row)
        transfer = jsonable(self.transfer_config())
        keys: dict[str, Any] = {"target": self.spec(row.target, row.target_pucks).to_dict(), "transfer": transfer}
        if trial.method in OPTION_METHODS:
            keys["partition"] = self.partition_fingerprint(row)
            keys["acting_rule"] = self.acting_rule
            if self.acting_confidence_rule is not None:
                keys["acting_confidence_rule"] = self.acting_confidence_rule
        else:
            for name in ("alpha", "option_epsilon", "option_step_cap", "option_place_steps", "option_kind"):
                transfer.pop(name)
            if trial.method == "dqn_shared_weights":
                keys["source"] = self.source_fingerprint(row)
        return fingerprint(keys)

    def trials(self) -> list[TrialKey]:
        """Every run, trial-major within the row order (first trials first); a DQN from scratch
        is one run per (target, trial), shared by the rows with that target (as the thesis's
        table repeats its DQN values)."""
        runs = {}
        for s in self.seed_values():
            for r in self.rows:
                for m in self.methods:
                    trial = TrialKey(r, s, m)
                    runs.setdefault(trial.key, trial)
        return list(runs.values())

    def scale(self) -> dict[str, Any]:
        return {**self.world_scale(), "trials": self.seeds, "size_threshold": self.size_threshold,
                "confidence_threshold": self.confidence_threshold, "target_steps": self.target_steps,
                "target_episodes": self.target_episodes,
                "target_exploration_steps": self.target_exploration_steps,
                "target_beta_anneal_steps": self.target_beta_anneal_steps,
                "source_extra_pucks": self.source_extra_pucks, "option_place_steps": self.option_place_steps,
                "stop_at_threshold": self.stop_at_threshold, "option_kind": self.option_kind,
                **({"source_collect_episodes": dict(self.source_collect_episodes)}
                   if self.source_collect_episodes else {}),
                "window": 50, "threshold": 0.8}


@dataclass(frozen=True)
class TrialKey:
    """One (row, trial, method) job."""

    row: str
    """Row key."""
    seed: int
    """Trial seed."""
    method: str
    """agents.transfer method id."""

    @property
    def target_key(self) -> str:
        row = ROWS[self.row]
        return f"{row.target}{row.target_pucks}"

    @property
    def key(self) -> str:
        if self.method == "dqn":  # no source: one run per target task
            return f"trial/dqn/{self.target_key}/t{self.seed}"
        return f"trial/{self.row}/t{self.seed}/{self.method}"


# ---------------------------------------------------------------------------------- jobs
def source_job(config: TableConfig, row_key: str, checkpoint: Path | None = None) -> dict[str, Any]:
    """Algorithm 2 on the row's source task with the campaign's seed: the dataset, the source
    DQN's weights and a summary of the run.

    The collection checkpoints to ``checkpoint`` (None: not at all) every
    ``checkpoint_interval`` env steps and resumes from it, so a source stopped with its session
    goes on from there (a 112 px source is about half an hour of a core) with the uninterrupted
    run's values; the file is removed once the values are made. The summary says ``resumed``
    where it did, and the cost log then counts the earlier sessions' part as the checkpoint kept it."""
    from abstraction.compute import set_threads
    from experiments.pipeline import collect_resumable

    t0 = time.perf_counter()
    set_threads(config.threads)
    row = config.row(row_key)
    env = config.source_spec(row).make()
    res, resumed = collect_resumable(env, config.source_collect_config(row), seed=config.seed, checkpoint=checkpoint)
    env.close()
    summary = {k: v for k, v in res.summary.items() if k != "curve"}
    value: dict[str, Any] = {"dataset": res.transitions, "weights": res.agent.weights_state(),
                             "summary": {**summary, "wall_s": time.perf_counter() - t0,
                                         **({"resumed": True} if resumed else {})}}
    return with_earlier_cost(value, res.agent.spent_before if resumed else None)


def partition_job(config: TableConfig, row_key: str, seed: int, checkpoint: Path | None,
                  data: Any) -> dict[str, Any]:
    """OPI on the source dataset with trial seed ``seed``: g, the quotient MDP and a summary.

    OPI checkpoints to ``checkpoint`` (None: not at all) after every fit and resumes there, so a
    partition stopped with its session loses at most a minute of a fit; a fit another partition of
    the same data already made (the source at other thresholds) comes from the campaign's fit cache."""
    from abstraction.compute import set_threads
    from experiments.pipeline import fit_partition, make_classifier, quotient_summary
    from sim.seeding import seed_everything

    t0 = time.perf_counter()
    set_threads(config.threads)
    row = config.row(row_key)
    env = config.source_spec(row).make()
    pc = config.partition_config()
    seed_everything(seed)
    classifier = make_classifier(env, pc.train, pc.precision, kind=config.classifier)
    env.close()
    result, agent = fit_partition(resolve(data), classifier, pc.opi, seed=seed, gamma=pc.gamma,
                                  checkpoint_path=checkpoint, fit_cache=fit_cache_beside(checkpoint))
    value: dict[str, Any] = {"partition": {"classifier": result.classifier, "quotient": agent.quotient,
                                           "summary": {**quotient_summary(result, agent),
                                                       "wall_s": time.perf_counter() - t0}}}
    return with_earlier_cost(value, {"wall_s": result.earlier_wall_seconds, "core_s": result.earlier_core_seconds})


def method_job(config: TableConfig, trial: TrialKey, checkpoint: Path | None, *inputs: Any) -> dict[str, Any]:
    """One method of one trial on the row's target task; ``inputs``: the source partition
    (option methods) or the source weights (shared weights), else none. Returns its record.

    Every method checkpoints to ``checkpoint`` (None: not at all) as it trains and resumes
    from it, so a trial stopped with its session goes on from there; the file is removed once
    the record is made. A resumed run's record equals an uninterrupted one's, but for its cost
    (``resumed``: True): ``wall_s`` and ``core_s`` count the earlier sessions' part as its
    checkpoint kept it (:meth:`DQNAgent.spent_seconds`), so :mod:`experiments.campaign.plan`
    estimates from the whole run's; from a checkpoint that did not keep it, ``wall_s`` is this
    process's part and ``core_s`` is left out."""
    from abstraction.compute import set_threads
    from agents.transfer import make_options, run_method
    from sim.seeding import seed_everything

    t0, cpu0 = time.perf_counter(), time.process_time()
    resumed = checkpoint is not None and Path(checkpoint).is_file()
    set_threads(config.threads)
    row = config.row(trial.row)
    tc = config.transfer_config()
    options, classifier, quotient, weights = [], None, None, None
    if trial.method in OPTION_METHODS:
        partition = resolve(inputs[0])
        classifier = partition["classifier"]
        options = make_options(partition["quotient"], tc.gamma, config.confidence_threshold, tc.option_kind,
                               config.confidence_rule, config.acting_rule, config.acting_confidence_rule)
        quotient = {k: partition["summary"][k] for k in ("num_states", "num_blocks", "iterations", "stop_reason")}
    elif trial.method == "dqn_shared_weights":
        weights = resolve(inputs[0])
    base = {"kind": "trial", **dataclasses.asdict(trial), "target": trial.target_key}
    if trial.method == "dqn":
        base["row"] = None  # shared by every row with this target
    if trial.method == "goal_option":
        options = [o for o in options if o.target_is_terminal]
        if not options:  # the trial's partition has no abstract goal state: nothing to run, not a "never"
            return {**base, "skipped": "the source partition has no option reaching the goal",
                    "num_options": 0, "source_quotient": quotient, "wall_s": time.perf_counter() - t0}
    env = config.spec(row.target, row.target_pucks).make()
    seed_everything(trial.seed)
    if checkpoint is not None:
        Path(checkpoint).parent.mkdir(parents=True, exist_ok=True)
    res = run_method(trial.method, env, tc, seed=trial.seed, options=options, classifier=classifier,
                     source_weights=weights, checkpoint_path=checkpoint)
    env.close()
    agreement = None
    if config.agreement_states and options:
        from experiments.agreement import partition_agreement
        source_env, target_env = config.source_spec(row).make(), config.spec(row.target, row.target_pucks).make()
        agreement = partition_agreement(source_env, classifier, partition["quotient"],
                                        confidence_threshold=config.confidence_threshold,
                                        other_envs={"target": target_env}, confidence_rule=config.confidence_rule,
                                        states=config.agreement_states, seed=config.seed)
        source_env.close()
        target_env.close()
    if checkpoint is not None:
        Path(checkpoint).unlink(missing_ok=True)
    cost = whole_cost(t0, cpu0, resumed, res["earlier_spent"])
    curve = res["curve"]
    return {**base, "steps_to_threshold": res["steps_to_threshold"], "final_success_rate": res["final_success_rate"],
            "episodes": res["episodes"], "end_steps": curve["end_steps"], "successes": curve["successes"],
            "returns": curve["returns"], "choices": curve["choices"] if options else None,
            "option_targets": res.get("option_targets"), "option_values": res.get("option_values"),
            "option_reached": res.get("option_reached"), "option_steps": res.get("option_steps"),
            "option_usage": res.get("option_usage"),
            "num_options": len(options), "source_quotient": quotient,
            **({"source_agreement": agreement} if agreement is not None else {}), **cost}


# ---------------------------------------------------------------------------------- stages
def jobs(config: TableConfig, out: Path) -> list[Job]:
    """The table's stage graph: the trials in priority order (trial-major), each source and
    partition just before the first trial that needs it."""
    def cached(name: str, codec: str = "pickle") -> Artifact:
        return Artifact.in_folder(out, f"sources/{name}", codec, config.reuse_from)

    graph: list[Job] = []
    made: set[str] = set()
    for trial in config.trials():
        row = config.row(trial.row)
        source, partition = f"source/{row.source_key}", f"partition/{row.source_key}/t{trial.seed}"
        needs: tuple[str, ...] = ()
        if trial.method != "dqn" and source not in made:
            stem = f"{row.source_key}_{config.source_fingerprint(row)}"
            source_checkpoint = checkpoint_path(out, source, config.source_fingerprint(row), ".pt")
            graph.append(Job(source, source_job, (config, trial.row, source_checkpoint), outputs={
                "dataset": cached(f"{stem}.npz", "transitions"), "weights": cached(f"{stem}_dqn.pt", "torch"),
                "summary": cached(f"{stem}.json", "json")}))
            made.add(source)
        if trial.method in OPTION_METHODS:
            if partition not in made:
                stem = f"{row.source_key}_t{trial.seed}_{config.partition_fingerprint(row)}"
                opi_checkpoint = checkpoint_path(out, partition, config.partition_fingerprint(row), ".opi")
                graph.append(Job(partition, partition_job, (config, trial.row, trial.seed, opi_checkpoint),
                                 needs=(f"{source}:dataset",), outputs={"partition": cached(f"{stem}.pkl")}))
                made.add(partition)
            needs = (partition,)
        elif trial.method == "dqn_shared_weights":
            needs = (f"{source}:weights",)
        checkpoint = checkpoint_path(out, trial.key, config.trial_fingerprint(trial), ".pt")
        graph.append(Job(trial.key, method_job, (config, trial, checkpoint), needs=needs,
                         fingerprint=config.trial_fingerprint(trial)))
    return graph


PRESETS: dict[str, Callable[..., TableConfig]] = {
    "reported": TableConfig, "tiny": TableConfig.tiny, "full": TableConfig.full,
    "figure-4-2": TableConfig.figure_4_2, "settled-g": TableConfig.settled_g}
"""The campaign's presets by name (``--preset``)."""


def borrowed_baselines(config: TableConfig) -> tuple[list[dict[str, Any]], dict[str, dict[str, str]]]:
    """The records of the baseline columns ``config`` does not run, from its ``baselines_from``
    folders (the first folder to hold a column gives all of it), and per borrowed column its
    preset and folder. Each folder's records are read as its preset's campaign over ``config``'s
    rows and trials would make them: a record of other settings is refused by name."""
    records: list[dict[str, Any]] = []
    borrowed: dict[str, dict[str, str]] = {}
    for preset, folder in config.baselines_from:  # the presets are checked by TableConfig.check
        if not (Path(folder) / LEDGER_FILE).is_file():
            raise CampaignError(f"baselines_from: no {LEDGER_FILE} in {folder!r}")
        missing = tuple(m for m in BASELINE_METHODS if m not in config.methods and METHOD_NAMES[m] not in borrowed)
        if not missing:
            break
        other = PRESETS[preset](rows=config.rows, seeds=config.seeds, seed=config.seed, methods=missing)
        found = ledger(other, Path(folder)).finished({t.key: other.trial_fingerprint(t) for t in other.trials()})
        for method in missing:
            mine = [r for r in found.values() if r["method"] == method]
            if mine:
                records += mine
                borrowed[METHOD_NAMES[method]] = {"preset": preset, "folder": str(folder)}
    return records, borrowed


@dataclass
class TableStats:
    """What a call of :func:`run_table` did."""

    total_jobs: int
    skipped: int
    new: int
    wall_s: float
    rows: list[dict[str, Any]]
    """Every finished (row, trial, method) record (old and new)."""
    sources: dict[str, dict[str, Any]]
    """Collection summary per source task."""
    partitions: dict[tuple[str, int], dict[str, Any]]
    """Quotient summary per (source task, trial seed)."""


def ledger(config: TableConfig, out: Path) -> Ledger:
    return Ledger.in_folder(out, LEDGER_FILE, config, experiment=EXPERIMENT_NAME, protocol=PROTOCOL)


def finished_trials(config: TableConfig, out: Path) -> int:
    """How many of the campaign's runs the ledger already holds."""
    keys = {t.key: config.trial_fingerprint(t) for t in config.trials()}
    return len(ledger(config, out).finished(keys))


def run_table(config: TableConfig, out: Path, *, on_result: Any = None) -> TableStats:
    """Run the missing (row, trial, method) jobs of ``config``, appending each as it finishes."""
    graph = jobs(config, out)
    run: CampaignRun = run_jobs(graph, runner=make_runner(config), ledger=ledger(config, out),
                                ship_values=bool(config.ray_address), run_nothing=config.report_only, only=config.only,
                                wait_for_held=not config.leave_held_jobs,
                                on_record=on_result)
    sources, partitions = {}, {}
    for job in graph:
        if job.key.startswith("source/") and job.outputs["summary"].exists():
            sources[job.key.split("/", 1)[1]] = job.outputs["summary"].load()
        elif job.key.startswith("partition/") and job.outputs["partition"].exists():
            row, seed = config.row(job.args[1]), job.args[2]
            partitions[(row.source_key, seed)] = job.outputs["partition"].load()["summary"]
    total = len(config.trials())
    new = len(run.new_keys)
    return TableStats(total, len(run.records) - new, new, run.wall_s, list(run.records.values()),
                      sources, partitions)

