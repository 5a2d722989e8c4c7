"""Transfer with options from a source task's quotient MDP (thesis 3.4, Table 4.1).

Options: one per abstract state m of the source quotient MDP. Option m's policy plans in that
quotient MDP with value iteration for a reward of 1 on every block whose next abstract state is
m (m made absorbing), and acts through the source classifier g like the quotient policy. It
ends when m is reached -- the next state projects to m (for the source's terminal state, which
has no actions to project: the executed action's predicted block leads to m) -- when the
episode ends, or after ``option_step_cap`` steps.

Target-task agent (:func:`train_with_options`): at each episode start it chooses one of the
options or "no option" epsilon-greedily on option values learned by Monte Carlo updates
``V[o] += alpha * (G - V[o])`` with G the discounted return of the whole episode; the option
runs, then the DQN finishes the episode. Every option step counts as a DQN env step (its
schedules and updates run on); option picks enter the DQN's replay as ordinary actions, option
places only with ``option_place_steps="learn"`` (the original stores them outside the DQN's
action range, so its DQN learns from option picks only: ``"skip"``, the default). Baselines: a
DQN from scratch and a DQN with the source DQN's weights copied.

Metric (:func:`steps_to_threshold`): env steps until the goal was reached in at least 80% of
the last 50 episodes; a run stops there (``stop_at_threshold``) or at its step budget.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from abstraction.classifiers.base import StateActionClassifier
from abstraction.quotient import QuotientMDP, QuotientPolicy
from agents.dqn import DQNAgent, DQNConfig, EpisodeStats, train_dqn
from agents.dqn import checkpoint as dqn_checkpoint
from agents.episodes import EpisodeLog, EpisodeRecord, run_steps
from agents.errors import AgentError
from agents.quotient_agent import obs_batch
from sim.config_fields import OMIT_AT_DEFAULT
from sim.seeding import episode_seed, make_rng

METHODS = ("options", "dqn", "dqn_shared_weights")
"""The three methods of Table 4.1."""
GOAL_OPTION = "goal_option"
"""Figure 4.2's fourth agent: options + DQN with only the option that reaches the source goal."""
ALL_METHODS = METHODS + (GOAL_OPTION,)
"""Every method :func:`run_method` runs."""
OPTION_METHODS = ("options", GOAL_OPTION)
"""The methods that need the source partition."""


TransferError = AgentError
"""Inconsistent transfer inputs (e.g. a source partition for another action space): an
:class:`~agents.errors.AgentError`."""


# ---------------------------------------------------------------------------------- options
OPTION_KINDS = ("state", "block")
"""``state``: one option per abstract state, reaching it within ``option_step_cap`` steps (the
thesis's text); ``block``: one option per state-action block b, planning toward b's next abstract
state and ending once an action g assigns to b is executed, with no cap but the episode's end
(the original code: ``OptionsAgent.set_goal`` rewards every block that leads to b's next state,
``TransferAgent.act`` ends the option when the executed action's block is b)."""


@dataclass
class Option:
    """Go to abstract state ``target`` of the source quotient MDP (``kind`` "state"), or execute
    state-action block ``target`` (``kind`` "block"), planning toward the state it leads to.

    Attributes:
        target: the abstract state the option reaches, or the block it executes.
        policy: quotient policy planning for "reach ``target``" (for a block: its next state).
        base: policy of the unmodified source quotient (maps states to abstract states).
        kind: one of :data:`OPTION_KINDS`.
    """

    target: int
    policy: QuotientPolicy
    base: QuotientPolicy
    kind: str = "state"

    @property
    def target_is_terminal(self) -> bool:
        """Whether the option ends in the source's goal (a block: whether it leads there)."""
        q = self.base.quotient
        state = q.block_next[self.target] if self.kind == "block" else self.target
        return bool(q.terminal[state])

    def step_cap(self, cap: int) -> int | None:
        """The most steps the option runs: ``cap`` for a state option, none (the episode's end)
        for a block option, as in the original."""
        return cap if self.kind == "state" else None

    def reached(self, action_block: int, next_proba: np.ndarray | None) -> bool:
        """Whether the step that took a block-``action_block`` action reached ``target`` (a
        block option: whether that block is ``target``).

        ``next_proba`` (A, K): g's scores of the next state (None when the episode ended).
        """
        if self.kind == "block":
            return action_block == self.target
        if self.base.quotient.block_next[action_block] == self.target and self.target_is_terminal:
            return True
        if next_proba is None or self.target_is_terminal:
            return False
        return int(self.base.abstract_states(next_proba[None])[0]) == self.target


def make_options(quotient: QuotientMDP, gamma: float = 0.9, confidence_threshold: float = 0.0,
                 kind: str = "state", confidence_rule: str = "ours",
                 acting_rule: str = "proportional", acting_confidence_rule: str | None = None) -> list[Option]:
    """One option per abstract state of ``quotient`` (states no block leads to are skipped), or
    with ``kind="block"`` one per state-action block that leads to a known abstract state. The
    options project and act by OPI's T_c rule ``confidence_rule`` (that of the partition) and
    pick an action of a block by ``acting_rule`` (:data:`abstraction.quotient.ACTING_RULES`);
    ``acting_confidence_rule`` (None: ``confidence_rule``) is the T_c rule they choose blocks by."""
    if kind not in OPTION_KINDS:
        raise TransferError(f"option kind must be one of {OPTION_KINDS}, got {kind!r}")
    base = QuotientPolicy(quotient, quotient.value_iteration(gamma), confidence_threshold,
                          confidence_rule=confidence_rule, acting_rule=acting_rule,
                          acting_confidence_rule=acting_confidence_rule)
    reaching: dict[int, QuotientPolicy] = {}

    def reach(m: int) -> QuotientPolicy:
        """The quotient policy planning for "reach abstract state m" (m made absorbing)."""
        if m not in reaching:
            leads_here = quotient.block_next == m
            goal = dataclasses.replace(quotient, terminal=quotient.terminal | (np.arange(quotient.num_states) == m))
            values = goal.value_iteration(gamma, block_reward=leads_here.astype(np.float64))
            reaching[m] = QuotientPolicy(goal, values, confidence_threshold, confidence_rule=confidence_rule,
                                         acting_rule=acting_rule, acting_confidence_rule=acting_confidence_rule)
        return reaching[m]

    if kind == "block":
        return [Option(k, reach(int(quotient.block_next[k])), base, "block") for k in range(quotient.num_blocks)
                if quotient.block_next[k] >= 0]
    return [Option(m, reach(m), base) for m in range(quotient.num_states) if (quotient.block_next == m).any()]


@dataclass
class OptionRun:
    """What one execution of an option did."""

    steps: int
    """Env steps taken."""
    reached: bool
    """Whether the option's abstract state was reached."""
    rewards: list[float]
    """Reward of each step."""
    actions: list[int]
    """Action of each step (as pushed into the DQN's replay)."""
    obs: dict[str, Any]
    """Observation after the last step."""
    episode_done: bool
    """Whether the env terminated or truncated during the option."""
    success: bool
    """Whether the goal was reached during the option."""


OptionStepLog = Callable[[dict[str, Any]], None]
"""Called after every step of an options-agent episode with what happened (see
:func:`train_with_options`)."""


def run_option(env: Any, obs: dict[str, Any], option: Option, classifier: StateActionClassifier,
               agent: DQNAgent | None, rng: np.random.Generator, step_cap: int,
               store_places: bool = False, on_step: OptionStepLog | None = None) -> OptionRun:
    """Execute ``option`` from ``obs`` until it reaches its state (a block option: executes its
    block), the episode ends or, for a state option, ``step_cap`` steps.

    Every step goes into ``agent`` (when given) through ``observe``: counted as an env step
    (learning on the DQN's schedule) and, for picks and with ``store_places`` for places, stored
    in replay as the plain action index.
    """
    if step_cap < 1:
        raise TransferError(f"option step cap must be >= 1, got {step_cap}")
    proba = classifier.predict_proba(obs_batch([obs]))[0]
    reached = False

    def policy(_obs: dict[str, Any]) -> int:
        return int(option.policy.act(proba[None], rng)[0])

    def stop(next_obs: dict[str, Any], action: int, done: bool) -> bool:
        nonlocal proba, reached
        before = proba
        block = int(proba[action].argmax())
        proba = None if done else classifier.predict_proba(obs_batch([next_obs]))[0]
        reached = option.reached(block, proba)
        if on_step is not None:
            on_step({"phase": "option", **step, "proba": before, "action": action, "block": block,
                     "abstract_state": int(option.base.abstract_states(before[None])[0]),
                     "option_reached": reached})
        return reached

    step: dict[str, Any] = {}

    def observe(o: dict[str, Any], action: int, reward: float, next_o: dict[str, Any], terminated: bool,
                truncated: bool, info: dict[str, Any] | None = None) -> None:
        step.update(obs=o, reward=reward)
        if agent is not None:
            placing = bool(o["holding"])
            agent.observe(o, action, reward, next_o, terminated, truncated, store=store_places or not placing)

    rollout = run_steps(env, obs, policy, on_step=observe, stop=stop, max_steps=option.step_cap(step_cap))
    return OptionRun(rollout.steps, reached, rollout.rewards, rollout.actions, rollout.obs,
                     rollout.done, rollout.success)


# ---------------------------------------------------------------------------------- choosing
@dataclass
class OptionValues:
    """Monte Carlo values of the choices ``0..n-1`` (options) and ``n`` ("no option")."""

    num_options: int
    alpha: float = 0.1
    values: np.ndarray = field(init=False)
    outcomes: dict[str, list[Any]] = field(init=False)
    """Per episode of a run: whether the chosen option reached its abstract state, and its steps."""

    def __post_init__(self) -> None:
        if not 0.0 < self.alpha <= 1.0:
            raise TransferError(f"alpha must be in (0, 1], got {self.alpha}")
        self.values = np.zeros(self.num_options + 1)
        self.outcomes = {"reached": [], "steps": []}

    @property
    def no_option(self) -> int:
        return self.num_options

    def choose(self, rng: np.random.Generator, epsilon: float) -> int:
        """Epsilon-greedy choice; ties among the best are broken uniformly at random."""
        if rng.random() < epsilon:
            return int(rng.integers(len(self.values)))
        best = np.flatnonzero(self.values == self.values.max())
        return int(rng.choice(best))

    def update(self, choice: int, episode_return: float) -> None:
        """Monte Carlo update ``V[c] += alpha * (G - V[c])``."""
        self.values[choice] += self.alpha * (float(episode_return) - self.values[choice])


# ---------------------------------------------------------------------------------- training
@dataclass
class TransferConfig:
    """Target-task training of :func:`train_with_options` and the baselines."""

    steps: int = 20_000
    """Env steps of target-task training per method (with ``episodes``: the most a run may take)."""
    episodes: int | None = field(default=None, metadata={OMIT_AT_DEFAULT: True})
    """Episode budget per method (thesis Figure 4.2: 1000 episodes a task); None: ``steps``
    alone. With both, a run ends at whichever it reaches first."""
    alpha: float = 0.1
    """Monte Carlo step size of the option values (thesis: 0.1)."""
    option_epsilon: float = 0.1
    """Exploration rate of the option choice."""
    option_step_cap: int = 10
    """Steps after which a state option that has not reached its state is stopped."""
    gamma: float = 0.9
    """Discount of the option values' returns and of the options' planning."""
    window: int = 50
    """Episodes in the success-rate window of the metric (thesis: 50)."""
    threshold: float = 0.8
    """Success rate the metric waits for (thesis: 80%)."""
    stop_at_threshold: bool = True
    """Stop a run at its first window that reaches ``threshold`` (its metric); False runs all steps."""
    option_place_steps: str = "skip"
    """How option place steps enter the DQN's replay: 'skip' (the original: they are stored outside
    the DQN's action range, so it learns from option picks only) or 'learn' (as ordinary actions)."""
    option_kind: str = "state"
    """'state': one option per abstract state, ending there or after option_step_cap steps (the
    thesis's text); 'block': one per state-action block, planning toward its next state and ending
    once the block is executed, uncapped (the original code)."""

    def __post_init__(self) -> None:
        if self.option_kind not in OPTION_KINDS:
            raise TransferError(f"option_kind must be one of {OPTION_KINDS}, got {self.option_kind!r}")
        if self.option_place_steps not in ("skip", "learn"):
            raise TransferError(f"option_place_steps must be 'skip' or 'learn', got {self.option_place_steps!r}")
        if self.episodes is not None and self.episodes < 1:
            raise TransferError(f"episodes must be >= 1 or None, got {self.episodes!r}")

    def reached(self, curve: EpisodeLog) -> bool:
        """Whether ``curve``'s last window reached the threshold and the run should stop."""
        return (self.stop_at_threshold and curve.episodes >= self.window
                and curve.recent_success_rate(self.window) >= self.threshold - 1e-12)

    def finished(self, curve: EpisodeLog, env_steps: int) -> bool:
        """Whether a run with ``curve`` after ``env_steps`` steps is over: its threshold reached
        (:meth:`reached`), its step budget or its episode budget spent."""
        return (self.reached(curve) or env_steps >= self.steps
                or (self.episodes is not None and curve.episodes >= self.episodes))
    dqn: DQNConfig = field(default_factory=DQNConfig.grid)
    """The target-task DQN (all three methods)."""

    @classmethod
    def thesis(cls, grid: bool, steps: int, *, exploration_steps: int = 10_000, beta_anneal_steps: int = 400_000,
               **overrides: Any) -> "TransferConfig":
        """The original's target-task runs: the thesis DQN (:meth:`DQNConfig.thesis`), a replay
        of min(100k, max(10k, steps)), epsilon 1 -> 0.1 over 10k steps and beta 0.4 -> 1 over
        400k (its ``--exploration-fraction 0.025 --max-time-steps 400000``; the importance
        weights, normalised by the largest, shrink the summed loss's steps as beta rises)."""
        dqn = DQNConfig.thesis(grid, exploration_steps=min(exploration_steps, steps), beta_anneal_steps=beta_anneal_steps,
                               replay_capacity=min(100_000, max(10_000, steps)))
        return dataclasses.replace(cls(steps=steps, dqn=dqn), **overrides)

    @classmethod
    def tiny(cls) -> "TransferConfig":
        """Seconds-long settings for tests."""
        return cls(steps=80, option_step_cap=4, window=5,
                   dqn=DQNConfig.tiny(learning_starts=30, train_frequency=4, replay_capacity=500))


def discounted_return(rewards: list[float], gamma: float) -> float:
    """``sum_t gamma^t r_t``."""
    return float(sum(r * gamma**t for t, r in enumerate(rewards)))


def train_with_options(env: Any, agent: DQNAgent, options: list[Option], classifier: StateActionClassifier,
                       config: TransferConfig, *, seed: int,
                       progress: Callable[[int], None] | None = None,
                       on_step: OptionStepLog | None = None,
                       checkpoint_path: Any = None) -> tuple[EpisodeLog, OptionValues]:
    """Options + DQN on the target task for ``config.steps`` env steps or ``config.episodes``
    episodes, whichever comes first (see the module docstring).

    The log's ``choices`` hold the option chosen per episode (``num_options``: "no option").
    ``on_step`` (for inspection; it costs a classifier call per DQN step) gets, after every step,
    a dict with ``episode``, ``choice``, ``option_target`` (None: no option), ``phase`` ("option"
    or "dqn"), ``obs`` (before the step), ``action``, ``reward``, ``proba`` (g's (A, K) scores of
    ``obs``), ``block`` (the action's predicted block), ``abstract_state`` (``obs`` projected on
    the source quotient) and, in the option phase, ``option_reached``.

    With ``checkpoint_path`` the run writes a checkpoint there (the DQN's, with the option values,
    the episodes so far and the choice generator) at the first episode end after every
    ``config.dqn.checkpoint_interval`` env steps and at its end, and, when one is there already,
    continues from it, ending exactly as an uninterrupted run.
    """
    rng = make_rng(seed)
    values = OptionValues(len(options), config.alpha)
    curve = EpisodeLog()
    episode = 0
    if checkpoint_path is not None and Path(checkpoint_path).is_file():
        episode = _restore_options_run(agent, checkpoint_path, rng, values, curve)
    interval = agent.config.checkpoint_interval
    next_checkpoint = (agent.env_steps // interval + 1) * interval
    while not config.finished(curve, agent.env_steps):  # also ends a resumed finished run
        obs, _ = env.reset(seed=episode_seed(seed, episode))
        start_steps = agent.env_steps
        choice = values.choose(rng, config.option_epsilon)
        rewards: list[float] = []
        done = success = False
        log = None if on_step is None else _step_log(on_step, episode, choice, options, classifier)
        if choice != values.no_option:
            run = run_option(env, obs, options[choice], classifier, agent, rng, config.option_step_cap,
                             store_places=config.option_place_steps == "learn", on_step=log)
            rewards += run.rewards
            obs, done, success = run.obs, run.episode_done, run.success
        values.outcomes["reached"].append(choice != values.no_option and run.reached)
        values.outcomes["steps"].append(run.steps if choice != values.no_option else 0)
        if not done:
            rest = run_steps(env, obs, agent.act, on_step=agent.observe_step if log is None else
                             _logged(agent.observe_step, log, options[0].base, classifier))
            rewards += rest.rewards
            success = success or rest.success
        values.update(choice, discounted_return(rewards, config.gamma))
        curve.add(EpisodeRecord(float(sum(rewards)), len(rewards), success,
                                agent.env_steps, choice))
        episode += 1
        if progress is not None:
            progress(agent.env_steps - start_steps)
        finished = config.finished(curve, agent.env_steps)
        if checkpoint_path is not None and (finished or agent.env_steps >= next_checkpoint):
            _save_options_run(agent, checkpoint_path, rng, values, curve, episode)
            next_checkpoint = (agent.env_steps // interval + 1) * interval
    return curve, values


_OPTIONS_RUN = "options_run"
"""The key of an options run's own state in its DQN checkpoint."""


def _save_options_run(agent: DQNAgent, path: Any, rng: np.random.Generator, values: OptionValues,
                      curve: EpisodeLog, episode: int) -> None:
    state = agent.state_dict()
    # plain Python values only: checkpoints are read with torch.load(weights_only=True)
    state[_OPTIONS_RUN] = {"episode": episode, "rng": rng.bit_generator.state,
                           "values": [float(v) for v in values.values],
                           "reached": [bool(v) for v in values.outcomes["reached"]],
                           "steps": [int(v) for v in values.outcomes["steps"]],
                           "curve": [(float(r.reward), int(r.length), bool(r.success), int(r.end_step), int(r.choice))
                                     for r in curve.records]}
    dqn_checkpoint.save(state, path)


def _restore_options_run(agent: DQNAgent, path: Any, rng: np.random.Generator, values: OptionValues,
                         curve: EpisodeLog) -> int:
    """Load an options run's checkpoint into ``agent``, ``rng``, ``values`` and ``curve``; returns
    the next episode's index."""
    state = dqn_checkpoint.read(path)
    run = state.get(_OPTIONS_RUN)
    if run is None:
        raise TransferError(f"{path} is a DQN checkpoint without an options run's state")
    if len(run["values"]) != len(values.values):
        raise TransferError(f"{path} holds values of {len(run['values']) - 1} options, this run has "
                            f"{values.num_options}")
    dqn_checkpoint.restore(agent, state, str(path))
    rng.bit_generator.state = run["rng"]
    values.values[:] = run["values"]
    values.outcomes = {"reached": list(run["reached"]), "steps": list(run["steps"])}
    for fields in run["curve"]:
        curve.add(EpisodeRecord(*fields))
    return int(run["episode"])


def _step_log(on_step: OptionStepLog, episode: int, choice: int, options: list[Option],
              classifier: StateActionClassifier) -> Callable[[dict[str, Any]], None]:
    """``on_step`` with the episode's fields added."""
    target = options[choice].target if choice < len(options) else None

    def log(fields: dict[str, Any]) -> None:
        on_step({"episode": episode, "choice": choice, "option_target": target, **fields})
    return log


def _logged(observe: Callable[..., None], log: Callable[[dict[str, Any]], None], base: QuotientPolicy,
            classifier: StateActionClassifier) -> Callable[..., None]:
    """A DQN step callback that also logs the step, with the state projected through g."""
    def step(obs: dict[str, Any], action: int, reward: float, next_obs: dict[str, Any], terminated: bool,
             truncated: bool, info: dict[str, Any] | None = None) -> None:
        observe(obs, action, reward, next_obs, terminated, truncated, info)
        proba = classifier.predict_proba(obs_batch([obs]))[0]
        log({"phase": "dqn", "obs": obs, "action": action, "reward": reward, "proba": proba,
             "block": int(proba[action].argmax()), "abstract_state": int(base.abstract_states(proba[None])[0])})
    return step


def train_plain(env: Any, agent: DQNAgent, config: TransferConfig, *, seed: int,
                progress: Callable[[int], None] | None = None, checkpoint_path: Any = None) -> EpisodeLog:
    """DQN alone on the target task (the baselines; ``agent`` may carry copied weights):
    :func:`~agents.dqn.train_dqn` until ``agent`` has taken ``config.steps`` env steps, played
    ``config.episodes`` episodes or, with ``stop_at_threshold``, its last window reaches the
    threshold.

    Episodes continue the agent's episode count (a fresh agent's episode ``e`` resets with
    ``episode_seed(seed, e)``); ``progress(n)`` gets each episode's steps. With
    ``checkpoint_path`` the run writes a checkpoint there on the DQN's schedule and, when one is
    there already, continues from it (ending exactly as an uninterrupted run). Returns this
    call's episodes (with a resumed run's earlier ones).
    """
    first = len(agent.history)

    def after_episode(stats: EpisodeStats) -> bool:
        if progress is not None:
            progress(stats.length)
        return config.finished(EpisodeLog(agent.history.records[first:]), agent.env_steps)

    result = train_dqn(env, agent.config, seed=seed, steps=config.steps, agent=agent, callback=after_episode,
                       checkpoint_path=checkpoint_path)
    return EpisodeLog(result.history.records[first:])


def steps_to_threshold(curve: EpisodeLog, window: int = 50, threshold: float = 0.8) -> int | None:
    """Env steps at the end of the first episode after which at least ``threshold`` of the last
    ``window`` episodes reached the goal (None: never)."""
    s = np.asarray(curve.successes, dtype=float)
    if len(s) < window:
        return None
    rate = np.convolve(s, np.ones(window) / window, mode="valid")
    hit = np.flatnonzero(rate >= threshold - 1e-12)
    return None if hit.size == 0 else int(curve.end_steps[hit[0] + window - 1])


def option_usage(choices: list[int], reached: list[bool], steps: list[int], successes: list[bool],
                 num_options: int) -> list[dict[str, Any]]:
    """What each choice of an options run did, from its per-episode record: per option (the last
    entry: "no option") the episodes it was chosen in, the share of those in which it reached its
    target, its mean steps, and the goal episodes among them. The record that shows where the
    run's goals came from (and where they did not)."""
    if not len(choices) == len(reached) == len(steps) == len(successes):
        raise TransferError(f"the per-episode lists differ in length: {len(choices)} choices, {len(reached)} "
                            f"reached, {len(steps)} steps, {len(successes)} successes")
    c, r = np.asarray(choices, dtype=np.int64), np.asarray(reached, dtype=bool)
    n, s = np.asarray(steps, dtype=np.float64), np.asarray(successes, dtype=bool)
    out = []
    for k in range(num_options + 1):
        m = c == k
        out.append({"choice": "no option" if k == num_options else k, "episodes": int(m.sum()),
                    "reached": float(r[m].mean()) if m.any() else None,
                    "mean_steps": float(n[m].mean()) if m.any() else None, "goals": int(s[m].sum())})
    return out


def run_method(method: str, env: Any, config: TransferConfig, *, seed: int,
               options: list[Option] | None = None, classifier: StateActionClassifier | None = None,
               source_weights: Any = None,
               progress: Callable[[int], None] | None = None,
               on_step: OptionStepLog | None = None, checkpoint_path: Any = None) -> dict[str, Any]:
    """One method of Table 4.1 on the target ``env``; returns its curve and metric (``on_step``:
    the option methods' step log, see :func:`train_with_options`; ``checkpoint_path``: every
    method checkpoints there and resumes from it, see :func:`train_plain` and
    :func:`train_with_options`), and ``earlier_spent``: what the sessions before this one spent on
    a run resumed from its checkpoint (:attr:`DQNAgent.spent_before`; zeros for a fresh run, None
    where the checkpoint did not say)."""
    if method not in ALL_METHODS:
        raise TransferError(f"unknown method {method!r}; choose from {', '.join(ALL_METHODS)}")
    agent = DQNAgent.for_env(env, config.dqn, seed=seed)
    extra: dict[str, Any] = {}
    if method in OPTION_METHODS:
        if method == GOAL_OPTION:
            options = [o for o in options or [] if o.target_is_terminal]
        if not options or classifier is None:
            raise TransferError(f"the {method} method needs options (one reaching the source goal for "
                                f"{GOAL_OPTION}) and the source classifier")
        if classifier.num_actions != env.action_space.n:
            raise TransferError(f"source classifier has {classifier.num_actions} actions, the target "
                                f"task {env.action_space.n}")
        curve, values = train_with_options(env, agent, options, classifier, config, seed=seed,
                                           progress=progress, on_step=on_step, checkpoint_path=checkpoint_path)
        extra = {"option_targets": [o.target for o in options],
                 "option_values": values.values.tolist(),
                 "option_reached": values.outcomes["reached"], "option_steps": values.outcomes["steps"],
                 "option_usage": option_usage(curve.choices, values.outcomes["reached"], values.outcomes["steps"],
                                              curve.successes, len(options))}
    else:
        if method == "dqn_shared_weights":
            if source_weights is None:
                raise TransferError("dqn_shared_weights needs the source DQN (agent or checkpoint)")
            agent.copy_weights_from(source_weights)
        curve = train_plain(env, agent, config, seed=seed, progress=progress, checkpoint_path=checkpoint_path)
    return {"method": method, "steps_to_threshold": steps_to_threshold(curve, config.window, config.threshold),
            "final_success_rate": curve.recent_success_rate(config.window),
            "episodes": curve.episodes, "curve": curve.to_dict(), "earlier_spent": agent.spent_before, **extra}
