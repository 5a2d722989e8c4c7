"""The pipeline steps every experiment is made of: experience collection, partitioning, transfer.

``scripts/collect.py``, ``scripts/partition.py``, ``scripts/transfer.py`` and ``scripts/demo.py``
are thin command lines over the functions here:

* :func:`collect` -- a DQN (optionally mixed with scripted-solver episodes) acts in a task; its
  last N transitions become a :class:`~abstraction.transitions.Transitions` dataset whose
  metadata names the task, the number of pucks, the grid size and the resolution.
* :func:`fit_partition` -- OPI with a classifier g, then the quotient MDP's agent (the one
  "partition, then plan" step of every experiment);
* :func:`partition` -- that on a dataset with g made by name (:func:`make_classifier`: the CNN for
  grid worlds and the DRN for pixels by default), and the quotient policy's success rate over
  seeded evaluation episodes;
* :func:`transfer_experiment` -- Table 4.1 for one (source, target) pair.

The campaigns (:mod:`experiments.figure_4_5`, :mod:`experiments.table_4_1`) run these as jobs.

Everything written to disk goes through :mod:`experiments.results` (atomic writes).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import gymnasium
import numpy as np

from abstraction.classifiers import registry as classifier_registry
from abstraction.classifiers.base import StateActionClassifier
from abstraction.classifiers.training import TrainConfig
from abstraction.opi import OPIConfig, OPIResult, online_partition_iteration
from abstraction.transitions import Transitions, check_metadata
from agents.dqn import DQNAgent, DQNConfig, EpisodeStats, train_dqn
from agents.episodes import EpisodeLog
from agents.quotient_agent import QuotientAgent, StepHook, evaluate_quotient_agent, obs_batch
from agents.scripted import scripted_action
from sim.config_fields import OMIT_AT_DEFAULT
from sim.errors import PucksError
from sim.seeding import episode_seed, make_rng, seed_everything


class PipelineError(PucksError, ValueError):
    """Bad input to an experiment (the CLIs print its message and exit non-zero)."""


def env_metadata(env: gymnasium.Env) -> dict[str, Any]:
    """What a dataset must record to be refused by another task: task, pucks, grid, resolution."""
    u = env.unwrapped
    return {
        "task": u.task.name,
        "num_pucks": int(u.num_pucks),
        "grid_size": None if u.grid_size is None else int(u.grid_size),
        "resolution": int(u.workspace.resolution),
    }


def load_dataset(path: str | os.PathLike[str], expect: dict[str, Any] | None = None) -> Transitions:
    """Load a dataset, refusing one recorded for another task / resolution (MetadataMismatchError)."""
    return Transitions.load(path, expect_metadata=expect)


def lockstep_copies(env: gymnasium.Env, n: int) -> list[gymnasium.Env] | None:
    """``n`` fresh copies of ``env`` for lockstep evaluation, or None where that does not pay:
    ``n`` <= 1, an env without a spec, or an executor that simulates (the arm)."""
    if n <= 1 or env.spec is None or not env.unwrapped.executor.applies_rules_exactly:
        return None
    return [gymnasium.make(env.spec) for _ in range(n)]


def make_classifier(env: gymnasium.Env, train: TrainConfig | None = None,
                    precision: str | None = None, *, kind: str = "auto") -> StateActionClassifier:
    """g for ``env`` of registered ``kind`` (:mod:`abstraction.classifiers.registry`); the default
    ``"auto"`` is the grid-world CNN for grid actions, the DRN for pixel actions.

    ``train`` None uses the classifier's own default training settings; ``precision`` (if given)
    replaces their ``precision``.
    """
    return classifier_registry.make_classifier(kind, env, train, precision)


# ---------------------------------------------------------------------------------- collect
@dataclass
class CollectConfig:
    """How experience is gathered for partitioning."""

    steps: int = 5_000
    """Env steps of DQN training / collection (with ``episodes``: the most it may take)."""
    num_transitions: int = 5_000
    """Newest transitions kept as the dataset (<= the DQN's replay capacity)."""
    scripted_fraction: float = 0.0
    """Fraction of episodes played by the scripted solver instead of the DQN (their steps still
    train the DQN); 0 is the thesis's pure DQN collection."""
    dqn: DQNConfig = field(default_factory=DQNConfig.grid)
    """The collecting DQN's hyperparameters."""
    checkpoint_every: int = 0
    """Write the resumable checkpoint every this many episodes (0: only at the end)."""
    episodes: int | None = field(default=None, metadata={OMIT_AT_DEFAULT: True})
    """Episode budget (thesis Figure 4.2: 1000 source episodes); None: ``steps`` alone. With
    both, collection ends at whichever it reaches first."""
    scripted_epsilon: float = field(default=0.0, metadata={OMIT_AT_DEFAULT: True})
    """Beyond the thesis: in the scripted solver's episodes, a uniformly random action with this
    probability instead of the solver's (the noise of the DQN's epsilon-greedy episodes), so the
    states the solver makes goal-able also show actions that miss the goal; 0: the solver alone."""

    def __post_init__(self) -> None:
        if self.checkpoint_every < 0:
            raise PipelineError(f"checkpoint_every must be >= 0, got {self.checkpoint_every}")
        if self.episodes is not None and self.episodes < 1:
            raise PipelineError(f"episodes must be >= 1 or None, got {self.episodes!r}")
        if self.steps < 1 or self.num_transitions < 1:
            raise PipelineError(f"steps and num_transitions must be >= 1, got {self.steps}, "
                                f"{self.num_transitions}")
        if self.num_transitions > self.dqn.replay_capacity:
            raise PipelineError(f"num_transitions={self.num_transitions} exceeds the replay "
                                f"capacity {self.dqn.replay_capacity}")
        if not 0.0 <= self.scripted_fraction <= 1.0:
            raise PipelineError(f"scripted_fraction must be in [0, 1], got {self.scripted_fraction}")
        if not 0.0 <= self.scripted_epsilon <= 1.0:
            raise PipelineError(f"scripted_epsilon must be in [0, 1], got {self.scripted_epsilon}")

    @classmethod
    def thesis(cls, grid: bool, steps: int, *, num_transitions: int | None = None,
               scripted_fraction: float = 0.0, exploration_steps: int | None = None,
               episodes: int | None = None, scripted_epsilon: float = 0.0,
               **dqn_overrides: Any) -> "CollectConfig":
        """Algorithm 2's collection with the thesis DQN (:meth:`DQNConfig.thesis`): ``steps`` env
        steps, the newest ``num_transitions`` (default: all, at most the replay) kept; epsilon
        anneals over ``exploration_steps`` (default half the run, as the original's 2-puck source
        collection); the replay holds max(10k, steps) unless ``replay_capacity`` is given;
        ``episodes`` ends it earlier once that many episodes are played."""
        schedule = {"replay_capacity": max(10_000, steps),
                    "exploration_steps": steps // 2 if exploration_steps is None else exploration_steps,
                    "beta_anneal_steps": steps, **dqn_overrides}
        dqn = DQNConfig.thesis(grid, **schedule)
        kept = min(steps, dqn.replay_capacity) if num_transitions is None else num_transitions
        return cls(steps=steps, num_transitions=kept, scripted_fraction=scripted_fraction, dqn=dqn, episodes=episodes,
                   scripted_epsilon=scripted_epsilon)

    @classmethod
    def tiny(cls) -> "CollectConfig":
        """Seconds-long settings for tests."""
        return cls(steps=150, num_transitions=150, scripted_fraction=0.3,
                   dqn=DQNConfig.tiny(learning_starts=50, train_frequency=4, replay_capacity=500))


@dataclass
class CollectResult:
    """Output of :func:`collect`."""

    transitions: Transitions
    agent: DQNAgent
    summary: dict[str, Any]


def collect(env: gymnasium.Env, config: CollectConfig, *, seed: int,
            progress: Callable[[int], None] | None = None,
            checkpoint_path: str | os.PathLike[str] | None = None, resume: bool = False,
            step_checkpoints: bool = False) -> CollectResult:
    """Train a DQN on ``env`` for ``config.steps`` steps (or ``config.episodes`` episodes, if
    sooner) and return its newest transitions.

    Episode ``e`` resets with ``episode_seed(seed, e)`` and is played by the scripted solver
    with probability ``scripted_fraction``, decided by a generator seeded from the episode
    index alone, so a run resumed from a checkpoint makes the same choices. Every step goes
    through ``agent.observe`` (replay + learning on schedule). ``progress(n)`` gets the steps
    of each finished episode.

    With ``checkpoint_path`` a checkpoint is written every ``config.checkpoint_every`` episodes
    and at the end; with ``resume`` an existing one there is continued, with the same result
    as an uninterrupted run with the same seed. ``step_checkpoints`` (where
    ``config.checkpoint_every`` is 0) writes one at the first episode end after every
    ``config.dqn.checkpoint_interval`` env steps instead, as a transfer trial does: when a
    checkpoint is written changes nothing in the result, so it is an argument, not part of the
    config a campaign fingerprints. The loop is :func:`agents.dqn.train_dqn`'s.
    """
    seed_everything(seed)
    agent = DQNAgent.for_env(env, config.dqn, seed=seed)
    if resume and checkpoint_path is not None and Path(checkpoint_path).exists():
        agent.load_checkpoint(checkpoint_path)
        if progress is not None:
            progress(agent.env_steps)

    def behaviour(episode: int) -> tuple[bool, np.random.Generator]:
        episode_rng = make_rng(episode_seed(seed + 1, episode))
        return bool(episode_rng.random() < config.scripted_fraction), episode_rng

    def act_for_episode(episode: int) -> Callable[[dict[str, Any]], int] | None:
        scripted, scripted_rng = behaviour(episode)
        if not scripted:
            return None

        def act(obs: dict[str, Any]) -> int:
            # drawn only when the option is on, so epsilon 0 replays the solver-only datasets exactly
            if config.scripted_epsilon > 0 and scripted_rng.random() < config.scripted_epsilon:
                return int(scripted_rng.integers(env.action_space.n))
            return scripted_action(env.unwrapped, scripted_rng)
        return act

    def after_episode(stats: EpisodeStats) -> bool:
        if progress is not None:
            progress(stats.length)
        return config.episodes is not None and agent.episodes >= config.episodes

    # resume=False: a checkpoint is continued only with ``resume``, and was loaded above
    if config.episodes is None or agent.episodes < config.episodes:
        every = None if step_checkpoints and config.checkpoint_every == 0 else config.checkpoint_every
        train_dqn(env, config.dqn, seed=seed, steps=config.steps, agent=agent, checkpoint_path=checkpoint_path,
                  resume=False, checkpoint_every_episodes=every, act_for_episode=act_for_episode,
                  callback=after_episode)
    behaviours = ["scripted" if behaviour(e)[0] else "dqn" for e in range(agent.episodes)]
    raw = agent.last_transitions(config.num_transitions)
    meta = {**env_metadata(env), "env_id": env.spec.id if env.spec else None, "source": "dqn", "scripted_fraction": config.scripted_fraction,
            "seed": seed}
    data = Transitions(raw["states"], raw["actions"], raw["rewards"], raw["next_states"],
                       raw["dones"], meta)
    dqn_eps = [s for s, b in zip(agent.history.successes, behaviours) if b == "dqn"]
    summary = {
        "metadata": meta,
        "env_steps": agent.env_steps,
        "episodes": agent.episodes,
        "num_transitions": len(data),
        "goal_transitions": int(data.dones.sum()),
        "dqn_episodes": len(dqn_eps),
        "dqn_success_rate_last50": float(np.mean(dqn_eps[-50:])) if dqn_eps else 0.0,
        "curve": {"end_steps": list(agent.history.end_steps),
                  "returns": list(agent.history.returns),
                  "behaviour": behaviours},
    }
    return CollectResult(data, agent, summary)


def collect_resumable(env: gymnasium.Env, config: CollectConfig, *, seed: int,
                      checkpoint: str | os.PathLike[str] | None) -> tuple[CollectResult, bool]:
    """:func:`collect` as a campaign job runs it: checkpointing to ``checkpoint`` (None: not at all)
    at the step cadence (``step_checkpoints``) and continuing from a checkpoint found there, with
    the uninterrupted run's values; the file is removed once they are made. Returns the result and
    whether it resumed (what the earlier sessions spent: ``result.agent.spent_before``)."""
    resumed = checkpoint is not None and Path(checkpoint).is_file()
    if checkpoint is not None:
        Path(checkpoint).parent.mkdir(parents=True, exist_ok=True)
    res = collect(env, config, seed=seed, checkpoint_path=checkpoint, resume=True, step_checkpoints=True)
    if checkpoint is not None:
        Path(checkpoint).unlink(missing_ok=True)
    return res, resumed


def random_transitions(env: gymnasium.Env, n: int, seed: int) -> Transitions:
    """At least ``n`` uniformly random-action transitions (whole episodes; episode ``e`` resets
    with seed ``seed + e``). A time-limit truncation is not terminal."""
    rng = make_rng(seed)
    obs, acts, rews, nxt, dones = [], [], [], [], []
    episode = 0
    while len(acts) < n:
        o, _ = env.reset(seed=seed + episode)
        episode += 1
        done = False
        while not done:
            a = int(rng.integers(env.action_space.n))
            o2, r, terminated, truncated, _ = env.step(a)
            obs.append(o), acts.append(a), rews.append(r), nxt.append(o2), dones.append(terminated)
            o, done = o2, terminated or truncated
    return Transitions(obs_batch(obs), np.array(acts), np.array(rews),
                       obs_batch(nxt), np.array(dones), env_metadata(env))


# ---------------------------------------------------------------------------------- partition
@dataclass
class PartitionConfig:
    """OPI, classifier training and evaluation settings of :func:`partition`."""

    opi: OPIConfig = field(default_factory=lambda: OPIConfig(max_blocks=10, size_threshold=10))
    """OPI thresholds (thesis pucks: at most 10 blocks)."""
    train: TrainConfig | None = None
    """Classifier g's training per OPI iteration; None takes g's own defaults (Adam for the grid
    CNN, momentum SGD for the DRN, which trains poorly with Adam in short runs)."""
    gamma: float = 0.9
    """Discount of the quotient MDP's value iteration."""
    eval_episodes: int = 50
    """Evaluation episodes of the quotient policy (thesis: 50)."""
    precision: str = "auto"
    """Classifier g's forward passes: 'auto', 'fp32' or 'bf16' (abstraction.compute)."""
    acting_rule: str = "proportional"
    """How the quotient policy picks an action of its chosen block (abstraction.quotient.ACTING_RULES)."""
    acting_confidence_rule: str | None = field(default=None, metadata={OMIT_AT_DEFAULT: True})
    """The T_c rule the quotient policy chooses its block by (None: OPI's ``confidence_rule``)."""
    eval_lockstep: int = 10
    """Evaluation envs stepped in lockstep, one classifier call a step for all (1: one env at a
    time; used only for rule-exact executors and without a step hook)."""

    @classmethod
    def tiny(cls) -> "PartitionConfig":
        """Seconds-long settings for tests."""
        return cls(opi=OPIConfig(max_blocks=6, size_threshold=5, max_iterations=3),
                   train=TrainConfig(steps=20, batch_size=16, eval_every=10),
                   eval_episodes=3)


@dataclass
class PartitionResult:
    """Output of :func:`partition`."""

    opi: OPIResult
    agent: QuotientAgent
    evaluation: EpisodeLog
    summary: dict[str, Any]


def quotient_summary(result: OPIResult, agent: QuotientAgent) -> dict[str, Any]:
    """Abstract states (their blocks, terminal flag, how many next states fell in) and abstract
    actions (their transition counts, reward, next abstract state, Q-value)."""
    q = agent.quotient
    state_sizes = np.bincount(result.next_state_blocks[result.next_state_blocks >= 0],
                              minlength=q.num_states)
    block_sizes = np.bincount(result.sa_labels, minlength=q.num_blocks)
    states = [{"id": m, "blocks": np.flatnonzero(q.membership[m]).tolist(),
               "terminal": bool(q.terminal[m]), "size": int(state_sizes[m]),
               "value": float(agent.values.state_values[m])} for m in range(q.num_states)]
    actions = [{"id": k, "size": int(block_sizes[k]), "reward": float(q.block_reward[k]),
                "next_state": int(q.block_next[k]), "q": float(agent.values.block_q[k])}
               for k in range(q.num_blocks)]
    return {"num_states": q.num_states, "num_blocks": q.num_blocks, "states": states,
            "actions": actions, "iterations": result.iterations, "stop_reason": result.stop_reason,
            "unreliable_next_states": int((result.next_state_blocks < 0).sum()),
            "fits": result.fits, "reused_fits": result.reused_fits}


def format_quotient(summary: dict[str, Any]) -> str:
    """The quotient MDP as text lines (for the demo's console output)."""
    lines = [f"quotient MDP: {summary['num_states']} abstract states, {summary['num_blocks']} "
             f"abstract actions (state-action blocks); OPI {summary['iterations']} iterations, "
             f"stopped: {summary['stop_reason']}"]
    for s in summary["states"]:
        kind = "terminal" if s["terminal"] else f"actions {s['blocks']}"
        lines.append(f"  state {s['id']}: {s['size']:5d} next states, {kind}, V={s['value']:.2f}")
    for a in summary["actions"]:
        lines.append(f"  action {a['id']}: {a['size']:5d} transitions, reward {a['reward']:.1f}, "
                     f"-> state {a['next_state']}, Q={a['q']:.2f}")
    return "\n".join(lines)


def fit_partition(data: Transitions, classifier: StateActionClassifier, opi: OPIConfig, *, seed: int,
                  gamma: float = 0.9, fitted_on_rewards: bool = False,
                  acting_rule: str = "proportional", acting_confidence_rule: str | None = None,
                  checkpoint_path: str | os.PathLike[str] | None = None,
                  fit_cache: str | os.PathLike[str] | None = None) -> tuple[OPIResult, QuotientAgent]:
    """OPI on ``data`` with ``classifier`` as g, then the quotient MDP's agent: the one
    "partition, then plan" step of every experiment.

    ``fitted_on_rewards``: ``classifier`` was already fitted on ``data``'s reward partition with
    this ``seed`` (:func:`abstraction.opi.fit_on_rewards`); OPI continues from it. The agent
    acts with OPI's confidence threshold, rule and projection (``min_block_area``), or chooses its
    block by ``acting_confidence_rule`` where that is given.
    ``checkpoint_path``: OPI's resumable checkpoint; ``fit_cache``: a folder of g's finished fits
    that runs on the same data share (both: see :func:`~abstraction.opi.online_partition_iteration`).
    """
    opi = dataclasses.replace(opi, seed=seed)
    result = online_partition_iteration(data, classifier, opi, fitted_on_rewards=fitted_on_rewards,
                                        checkpoint_path=checkpoint_path, fit_cache=fit_cache)
    agent = QuotientAgent.from_opi(result, data.rewards, gamma=gamma, confidence_threshold=opi.confidence_threshold,
                                   seed=seed, min_block_area=opi.min_block_area, confidence_rule=opi.confidence_rule,
                                   acting_rule=acting_rule, acting_confidence_rule=acting_confidence_rule)
    return result, agent


def partition(data: Transitions, env: gymnasium.Env, config: PartitionConfig, *, seed: int,
              hook: StepHook | None = None,
              progress: Callable[[], None] | None = None,
              reward_fit: StateActionClassifier | None = None,
              checkpoint_path: str | os.PathLike[str] | None = None,
              fit_cache: str | os.PathLike[str] | None = None) -> PartitionResult:
    """OPI on ``data`` (which must match ``env``'s task / resolution), then evaluate the
    quotient policy in ``env`` for ``config.eval_episodes`` seeded episodes.
    ``checkpoint_path``, ``fit_cache``: OPI's resumable checkpoint and g's fit cache (see
    :func:`fit_partition`).

    ``reward_fit``: g already fitted on ``data``'s reward partition with this ``seed``
    (:func:`abstraction.opi.fit_on_rewards`, shared by the cells of a grid); OPI continues from it
    (it is modified) instead of fitting a fresh classifier first.
    """
    check_metadata(data.metadata, env_metadata(env), source="dataset")
    seed_everything(seed)
    classifier = make_classifier(env, config.train, config.precision) if reward_fit is None else reward_fit
    result, agent = fit_partition(data, classifier, config.opi, seed=seed, gamma=config.gamma,
                                  fitted_on_rewards=reward_fit is not None, acting_rule=config.acting_rule,
                                  acting_confidence_rule=config.acting_confidence_rule,
                                  checkpoint_path=checkpoint_path, fit_cache=fit_cache)
    evaluation = evaluate_quotient_agent(agent, env, episodes=config.eval_episodes, seed=seed,
                                         hook=hook, progress=progress,
                                         lockstep_envs=lockstep_copies(env, config.eval_lockstep))
    summary = {"quotient": quotient_summary(result, agent), "evaluation": evaluation.evaluation_summary(),
               "metadata": dict(data.metadata), "num_transitions": len(data)}
    return PartitionResult(result, agent, evaluation, summary)


# ---------------------------------------------------------------------------------- transfer
def transfer_experiment(source_data: Transitions, source_env: gymnasium.Env, target_env: gymnasium.Env,
                        partition_config: PartitionConfig, config: Any, *, seed: int,
                        methods: tuple[str, ...] | None = None, source_weights: Any = None,
                        progress: Callable[[str, int], None] | None = None,
                        on_option_step: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Table 4.1 for one (source, target) pair: OPI on the source dataset gives the options;
    each method then trains on the target task (``config``: a :class:`~agents.transfer.TransferConfig`).
    ``on_option_step`` gets the option methods' steps (:func:`agents.transfer.train_with_options`).

    The source dataset must match ``source_env`` (task, pucks, grid, resolution) and the target
    task must have the same action space and resolution as the source.
    """
    from agents.transfer import METHODS, OPTION_METHODS, make_options, run_method

    methods = tuple(METHODS if methods is None else methods)
    check_metadata(source_data.metadata, env_metadata(source_env), source="source dataset")
    src, tgt = env_metadata(source_env), env_metadata(target_env)
    for key in ("grid_size", "resolution"):
        if src[key] != tgt[key]:
            raise PipelineError(f"source task has {key}={src[key]!r} but target task has {key}={tgt[key]!r}; "
                                f"options and shared weights need the same action space")
    options: list[Any] = []
    classifier = None
    quotient: dict[str, Any] | None = None
    if any(m in OPTION_METHODS for m in methods):
        seed_everything(seed)
        classifier = make_classifier(source_env, partition_config.train, partition_config.precision)
        result, agent = fit_partition(source_data, classifier, partition_config.opi, seed=seed,
                                      gamma=partition_config.gamma)
        quotient = quotient_summary(result, agent)
        options = make_options(agent.quotient, config.gamma, partition_config.opi.confidence_threshold,
                               config.option_kind, partition_config.opi.confidence_rule)
    results = {}
    for method in methods:
        seed_everything(seed)
        results[method] = run_method(
            method, target_env, config, seed=seed, options=options, classifier=classifier,
            source_weights=source_weights,
            progress=None if progress is None else (lambda n, m=method: progress(m, n)),
            on_step=on_option_step if method in OPTION_METHODS else None)
    return {"source": src, "target": tgt, "seed": seed, "source_quotient": quotient,
            "num_options": len(options), "metric": f"env steps until the goal is reached in >= "
            f"{config.threshold:.0%} of the last {config.window} episodes",
            "results": results}
