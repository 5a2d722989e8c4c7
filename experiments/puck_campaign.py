"""The settings every puck-world campaign shares: seeds, the world's scale, Algorithm 2's
experience collection, and OPI with its classifier g.

:class:`~experiments.figure_4_5.SweepConfig` (Figure 4.5) and
:class:`~experiments.table_4_1.TableConfig` (Table 4.1, Figure 4.2) extend it; each field is
defined and checked here once, and the collection and training configs both campaigns run are
built here once.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from envs.pucks import DEFAULT_WORKSPACE_SIZE
from envs.task_table import TaskSpec
from experiments.campaign import CampaignConfig, CampaignError
from sim.config_fields import OMIT_AT_DEFAULT

SETTLED_G: dict[str, Any] = {"classifier": "drn_context", "augment": "d4", "train_steps": 1500, "warm_steps": 500}
"""Beyond the thesis: g as issue 17's benchmark and Figure 4.5's selection seed settled it (the
DRN with coordinate and scene-context features, trained on the table's D4 symmetries, 1500 steps
for OPI's first fit and 500-step warm refits after it)."""

SETTLED_SCRIPTED_EPSILON = 0.2
"""Beyond the thesis: the data setting that goes with :data:`SETTLED_G` where the selection seed
chose it (the scripted episodes take a uniformly random action this often)."""


@dataclass(frozen=True)
class PuckCampaignConfig(CampaignConfig):
    """Seeds, scale, collection and partition settings of a puck-world campaign."""

    seed: int = 0
    """First seed: run i (a Figure 4.5 seed, a Table 4.1 trial) has seed ``seed + i``."""
    seeds: int = 5
    """Seeds (Figure 4.5) or trials per row (Table 4.1); the thesis: 20 and 10."""
    resolution: int = 112
    """Height-map side R [px] on the 0.448 m table (4 mm a pixel at 112; ignored in a grid world)."""
    grid_size: int | None = None
    """C of a C x C grid world; None: the continuous pucks world."""
    collect_steps: int = 10_000
    """Env steps of the collecting DQN (Algorithm 2; thesis: 40k for 2 pucks, 800k for 3)."""
    num_transitions: int = 10_000
    """Newest collected transitions kept as OPI's dataset (thesis: 20k)."""
    scripted_fraction: float = 0.5
    """Fraction of collection episodes the scripted solver plays (their steps train the DQN too);
    0 is the thesis's pure DQN experience."""
    scripted_epsilon: float = field(default=0.0, metadata={OMIT_AT_DEFAULT: True})
    """Beyond the thesis: in the scripted episodes, a uniformly random action with this
    probability instead of the solver's, so goal-able states also show actions that miss the goal
    (0: the solver alone)."""
    collect_exploration_steps: int | None = None
    """Steps over which the collecting DQN's epsilon falls to 0.1 (None: half the run, as the
    original's 2-puck collection)."""
    collect_episodes: int | None = None
    """Episode budget of the collecting DQN (thesis Figure 4.2: 1000); None: collect_steps
    alone; with both, collection ends at whichever comes first."""
    classifier: str = "auto"
    """g: a registered classifier kind (auto: the CNN in a grid world, the DRN on pixels)."""
    train_steps: int = 300
    """g's optimiser steps per OPI iteration on the thesis DRN schedule (thesis: 1500)."""
    train_batch: int = 64
    """g's mini-batch size (thesis: 64)."""
    train_lr_drops: tuple[float, ...] | None = field(default=None, metadata={OMIT_AT_DEFAULT: True})
    """Beyond the thesis: the fractions of g's fit at which its learning rate drops tenfold, e.g.
    0.667 0.833 for a longer first stage at 0.1 (``TrainConfig.thesis_drn``'s ``lr_drops``; warm
    refits scale the milestones); None: the thesis's thirds."""
    deduplicate: bool = True
    """Train g on one copy of each distinct (state, action, block) pair (the original's --deduplicate)."""
    warm_steps: int | None = None
    """Beyond the thesis: g's refits in OPI's later iterations start from the last fit and train
    this many steps (None: every fit from scratch, the thesis)."""
    augment: str = field(default="none", metadata={OMIT_AT_DEFAULT: True})
    """g's training images: none (the thesis) or d4 (beyond the thesis: each pair also as the
    table's seven other rotations and reflections, which the world's rules commute with)."""
    selection: str = "ours"
    """g's kept weights: ours (the best of evaluations every min(100, steps/3) steps on at most 2000
    held-out pairs) or original (every 100 steps on the whole 20% split, the earliest best)."""
    max_blocks: int = 10
    """OPI's limit on state-action blocks (thesis pucks: 10)."""
    max_iterations: int = 20
    """OPI's iteration limit, generous enough that convergence or max_blocks stops a run."""
    acting_rule: str = "proportional"
    """How the quotient policy (and an option) picks an action of its chosen block: proportional
    (to confidence: ours), most_confident (the original's default), region_centre (beyond the
    thesis: the centre of the block's largest connected region of confident pixels) or
    neighbour_agreement (beyond the thesis: among the block's pixels whose 3 x 3 neighbours agree most)
    or deepest (beyond the thesis: among the block's pixels farthest from its edge)."""
    confidence_rule: str = "ours"
    """OPI's T_c rule: ours (predictions below T_c leave a state's block set: the thesis's text),
    original (the original code: T_c gates only the counting toward T_a) or original_exclude."""
    acting_confidence_rule: str | None = field(default=None, metadata={OMIT_AT_DEFAULT: True})
    """Beyond the thesis: the T_c rule the quotient policy and the options choose their block by,
    where it differs from ``confidence_rule`` (original under ours: T_c projects states and does not
    gate acting); None: ``confidence_rule``, as the thesis."""
    merge_confused: bool = field(default=False, metadata={OMIT_AT_DEFAULT: True})
    """Beyond the thesis: after each OPI split, merge the same-reward blocks g cannot tell apart
    (:mod:`abstraction.merging`); False: OPI only splits, the thesis."""
    prior_correction: bool = field(default=False, metadata={OMIT_AT_DEFAULT: True})
    """Beyond the thesis: read g under its fit's block frequencies instead of the balanced
    training's (:func:`abstraction.classifiers.base.correct_for_prior`), in OPI's projection, the
    quotient policy and the options; False: the thesis's balanced g."""
    replay_capacity: int | None = field(default=None, metadata={OMIT_AT_DEFAULT: True})
    """Transitions the DQNs' replays hold (thesis 4.1: 10k); None: the presets' max(10k, steps)
    for collection (and min(100k, max(10k, steps)) on a Table 4.1 target task)."""
    fused_adam: bool = field(default=False, metadata={OMIT_AT_DEFAULT: True})
    """The DQNs' Adam (the grid world's) on torch's fused kernel: the same rule, about 1.2x the
    grid DQN's updates per core-second, last-bit differences from the loop (``DQNConfig.fused_adam``)."""

    def check(self) -> None:
        """Raise :class:`CampaignError` naming the first bad shared setting."""
        super().check()
        for name in ("seeds", "resolution", "collect_steps", "num_transitions", "max_blocks",
                     "max_iterations", "train_batch"):
            if getattr(self, name) < 1:
                raise CampaignError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if self.train_steps < 3:
            raise CampaignError(f"train_steps must be >= 3 (the schedule divides it in thirds), "
                                f"got {self.train_steps!r}")
        if self.replay_capacity is not None and not 1 <= self.num_transitions <= self.replay_capacity:
            raise CampaignError(f"replay_capacity must be None or hold num_transitions={self.num_transitions}, "
                                f"got {self.replay_capacity!r}")
        if self.collect_episodes is not None and self.collect_episodes < 1:
            raise CampaignError(f"collect_episodes must be >= 1 or None, got {self.collect_episodes!r}")
        if self.num_transitions > self.collect_steps:
            raise CampaignError(f"num_transitions={self.num_transitions} exceeds collect_steps={self.collect_steps}")
        if not 0.0 <= self.scripted_fraction <= 1.0:
            raise CampaignError(f"scripted_fraction must be in [0, 1], got {self.scripted_fraction!r}")
        if not 0.0 <= self.scripted_epsilon <= 1.0:
            raise CampaignError(f"scripted_epsilon must be in [0, 1], got {self.scripted_epsilon!r}")
        if self.grid_size is not None and self.grid_size < 2:
            raise CampaignError(f"grid_size must be >= 2 or None, got {self.grid_size!r}")
        if self.grid_size is None and self.resolution % 4:
            raise CampaignError(f"resolution must be a multiple of 4 (the DRN downsamples by 4), "
                                f"got {self.resolution}")
        from abstraction.classifiers.registry import classifier_kinds
        from abstraction.opi import CONFIDENCE_RULES

        if self.warm_steps is not None and self.warm_steps < 1:
            raise CampaignError(f"warm_steps must be >= 1 or None, got {self.warm_steps!r}")
        from abstraction.classifiers.training import AUGMENTATIONS, TrainingError, lr_drop_steps

        if self.train_lr_drops is not None:
            try:
                lr_drop_steps(self.train_lr_drops, self.train_steps)
            except TrainingError as exc:
                raise CampaignError(f"train_lr_drops: {exc}") from None

        if self.augment not in AUGMENTATIONS:
            raise CampaignError(f"augment must be one of {', '.join(AUGMENTATIONS)}, got {self.augment!r}")
        if self.selection not in ("ours", "original"):
            raise CampaignError(f"selection must be ours or original, got {self.selection!r}")
        from abstraction.quotient import ACTING_RULES

        if self.acting_rule not in ACTING_RULES:
            raise CampaignError(f"unknown acting_rule {self.acting_rule!r}; expected one of {', '.join(ACTING_RULES)}")
        for name, value in (("confidence_rule", self.confidence_rule),
                            ("acting_confidence_rule", self.acting_confidence_rule or self.confidence_rule)):
            if value not in CONFIDENCE_RULES:
                raise CampaignError(f"unknown {name} {value!r}; expected one of {', '.join(CONFIDENCE_RULES)}")

        if self.classifier not in classifier_kinds():
            raise CampaignError(f"unknown classifier {self.classifier!r}; expected one of "
                                f"{', '.join(classifier_kinds())}")

    @staticmethod
    def check_thresholds(size_thresholds: tuple[int, ...], confidence_thresholds: tuple[float, ...]) -> None:
        """Raise :class:`CampaignError` naming a bad OPI threshold T_a (an integer >= 0) or T_c (in [0, 1])."""
        for ta in size_thresholds:
            if int(ta) != ta or ta < 0:
                raise CampaignError(f"size threshold T_a must be an integer >= 0, got {ta!r}")
        for tc in confidence_thresholds:
            if not 0.0 <= tc <= 1.0:
                raise CampaignError(f"confidence threshold T_c must be in [0, 1], got {tc!r}")

    # ---------------------------------------------------------------- derived
    @property
    def is_grid(self) -> bool:
        return self.grid_size is not None

    def seed_values(self) -> list[int]:
        return [self.seed + i for i in range(self.seeds)]

    def spec(self, task: str, num_pucks: int | None = None) -> TaskSpec:
        """The env of ``task`` (an alias, id or goal kind) at this campaign's scale."""
        if self.is_grid:
            return TaskSpec(task, num_pucks=num_pucks, grid_size=self.grid_size)
        return TaskSpec(task, num_pucks=num_pucks, resolution=self.resolution)

    def collect_config(self, episodes: int | None = None) -> Any:
        """Algorithm 2's collection: the thesis DQN with this campaign's schedule and scripted
        share; ``episodes`` (None: ``collect_episodes``) is its episode budget."""
        from experiments.pipeline import CollectConfig

        return CollectConfig.thesis(self.is_grid, self.collect_steps, num_transitions=self.num_transitions,
                                    scripted_fraction=self.scripted_fraction,
                                    exploration_steps=self.collect_exploration_steps,
                                    episodes=self.collect_episodes if episodes is None else episodes,
                                    scripted_epsilon=self.scripted_epsilon, **self.dqn_overrides())

    def dqn_overrides(self) -> dict[str, Any]:
        """The DQNConfig fields this campaign sets on every DQN it trains (collection and target)."""
        replay = {} if self.replay_capacity is None else {"replay_capacity": self.replay_capacity}
        return {"device": "cpu", "precision": self.precision, "fused_adam": self.fused_adam, **replay}

    def train_config(self) -> Any:
        """g's training per OPI iteration: the thesis DRN schedule at ``train_steps`` (None in a
        grid world: the CNN keeps its own thesis 4.1 settings)."""
        if self.is_grid:
            return None
        from abstraction.classifiers.training import TrainConfig

        if self.selection == "original":
            return TrainConfig.original_drn(self.train_steps, lr_drops=self.train_lr_drops,
                                            batch_size=self.train_batch, device="cpu",
                                            precision=self.precision, deduplicate=self.deduplicate,
                                            warm_steps=self.warm_steps, augment=self.augment)
        return TrainConfig.thesis_drn(self.train_steps, lr_drops=self.train_lr_drops,
                                      batch_size=self.train_batch, device="cpu",
                                      precision=self.precision, deduplicate=self.deduplicate,
                                      warm_steps=self.warm_steps, augment=self.augment)

    def world_scale(self) -> dict[str, Any]:
        """The world and collection scale reported beside every number."""
        world = {"grid_size": self.grid_size} if self.is_grid else {
            "resolution": self.resolution, "workspace_m": DEFAULT_WORKSPACE_SIZE,
            "pixel_m": DEFAULT_WORKSPACE_SIZE / self.resolution}
        return {**world, "seeds": self.seeds, "collect_steps": self.collect_steps,
                "collect_episodes": self.collect_episodes,
                **({"replay_capacity": self.replay_capacity} if self.replay_capacity is not None else {}),
                "transitions": self.num_transitions, "scripted_fraction": self.scripted_fraction,
                "scripted_epsilon": self.scripted_epsilon, "classifier": self.classifier,
                "drn_steps": self.train_steps, "drn_batch": self.train_batch,
                "max_blocks": self.max_blocks, "max_iterations": self.max_iterations,
                "confidence_rule": self.confidence_rule, "deduplicate": self.deduplicate,
                "selection": self.selection, "warm_steps": self.warm_steps, "acting_rule": self.acting_rule,
                "augment": self.augment, **({"merge_confused": True} if self.merge_confused else {}),
                **({"prior_correction": True} if self.prior_correction else {}),
                **({"acting_confidence_rule": self.acting_confidence_rule} if self.acting_confidence_rule else {}),
                **({"drn_lr_drops": list(self.train_lr_drops)} if self.train_lr_drops is not None else {})}

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
