"""Options transfer (thesis 3.4): termination, Monte Carlo option values, option steps in replay.

Uses the 3 x 3 grid world with 2 pucks and a hand-written *oracle* classifier that knows the
minimal partition of stacking (pick a puck / nothing while empty-handed; place on a puck /
place on the table while holding), so the options' behaviour is exactly predictable.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch

import envs  # noqa: F401  (registers the gymnasium ids)
from agents.dqn import DQNAgent, DQNConfig
from agents.episodes import EpisodeLog
from agents.transfer import (OptionValues, TransferConfig, TransferError, make_options, option_usage, run_option,
                             steps_to_threshold, train_with_options)
from benchmarks.options_vs_dqn import EMPTY, GOAL, HOLDING, NOTHING, PICK, PLACE_ON_PUCK, PLACE_ON_TABLE
from benchmarks.options_vs_dqn import GridOracle as OracleClassifier
from benchmarks.options_vs_dqn import stacking_quotient
from sim.seeding import make_rng

GRID = 3


@pytest.fixture
def env():
    e = gymnasium.make("pucks/GridStack-v0", grid_size=GRID, num_pucks=2)
    yield e
    e.close()


def option_to(options, target):
    return next(o for o in options if o.target == target)


def test_one_option_per_reachable_abstract_state() -> None:
    options = make_options(stacking_quotient())
    assert sorted(o.target for o in options) == [EMPTY, HOLDING, GOAL]


def test_options_choose_blocks_by_their_acting_rule_and_project_by_the_partition_s() -> None:
    for options in (make_options(stacking_quotient(), confidence_threshold=0.9, acting_confidence_rule="original"),
                    make_options(stacking_quotient(), confidence_threshold=0.9, kind="block",
                                 acting_confidence_rule="original")):
        for option in options:
            for policy in (option.policy, option.base):
                assert (policy.confidence_rule, policy.acting_confidence_rule) == ("ours", "original")
    assert {o.policy.acting_confidence_rule for o in make_options(stacking_quotient())} == {"ours"}


def test_option_ends_when_its_abstract_state_is_reached(env) -> None:
    clf = OracleClassifier(GRID)
    options = make_options(stacking_quotient())
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        run = run_option(env, obs, option_to(options, HOLDING), clf, None, make_rng(seed), step_cap=10)
        assert run.reached and run.steps == 1 and not run.episode_done
        assert run.obs["holding"] == 1  # a puck was picked: the "holding" abstract state
        # from there, the option to the source's goal places it on the other puck and ends
        run2 = run_option(env, run.obs, option_to(options, GOAL), clf, None, make_rng(seed), step_cap=10)
        assert run2.reached and run2.steps == 1 and run2.success and run2.episode_done
        assert run2.rewards == [10.0]


def test_block_options_plan_toward_their_block_and_end_when_it_is_executed(env) -> None:
    """The original code's options: one per state-action block b, acting toward b's next state and
    ending once an action of block b is executed, with no step cap."""
    clf = OracleClassifier(GRID)
    options = make_options(stacking_quotient(), kind="block")
    assert [o.target for o in options] == [PICK, PLACE_ON_PUCK, NOTHING, PLACE_ON_TABLE]
    assert [o.target_is_terminal for o in options] == [False, True, False, False]
    assert options[PICK].step_cap(1) is None  # uncapped: only the episode's end bounds it
    obs, _ = env.reset(seed=0)
    run = run_option(env, obs, options[PICK], clf, None, make_rng(0), step_cap=10)
    assert run.steps == 1 and run.reached and run.obs["holding"] == 1
    run2 = run_option(env, run.obs, options[PLACE_ON_PUCK], clf, None, make_rng(0), step_cap=10)
    assert run2.steps == 1 and run2.success and run2.rewards == [10.0]
    # from an empty hand, "place on a puck" first picks (toward the holding state) and then places:
    # two steps, even under a step cap of one, which binds state options only
    obs, _ = env.reset(seed=0)
    run3 = run_option(env, obs, options[PLACE_ON_PUCK], clf, None, make_rng(0), step_cap=1)
    assert run3.steps == 2 and run3.reached and run3.success
    with pytest.raises(TransferError, match="'per-pixel'"):
        make_options(stacking_quotient(), kind="per-pixel")


def test_option_to_goal_plans_through_intermediate_state(env) -> None:
    obs, _ = env.reset(seed=3)
    run = run_option(env, obs, option_to(make_options(stacking_quotient()), GOAL),
                     OracleClassifier(GRID), None, make_rng(0), step_cap=10)
    assert run.steps == 2 and run.reached and run.success


def test_option_stops_at_step_cap(env) -> None:
    obs, _ = env.reset(seed=1)
    run = run_option(env, obs, option_to(make_options(stacking_quotient()), GOAL),
                     OracleClassifier(GRID), None, make_rng(0), step_cap=1)
    assert run.steps == 1 and not run.reached and not run.episode_done


def test_monte_carlo_update_moves_values_toward_the_return() -> None:
    values = OptionValues(num_options=2, alpha=0.1)
    values.update(1, 5.0)
    assert values.values[1] == pytest.approx(0.5)
    values.update(1, 5.0)
    assert values.values[1] == pytest.approx(0.95)  # 0.5 + 0.1 * (5 - 0.5)
    values.update(1, 0.0)
    assert values.values[1] == pytest.approx(0.855)
    assert values.values[0] == 0.0 and values.values[values.no_option] == 0.0
    # greedy choice follows the values; epsilon 1 explores every choice
    rng = make_rng(0)
    assert all(values.choose(rng, 0.0) == 1 for _ in range(20))
    assert set(values.choose(rng, 1.0) for _ in range(200)) == {0, 1, 2}


def test_option_places_stay_out_of_the_replay_by_default_but_count_as_steps(env) -> None:
    """The original stores option places outside the DQN's action range: it learns from picks only."""
    agent = DQNAgent.for_env(env, DQNConfig.tiny(batch_size=2, learning_starts=10_000, grid_hidden=16),
                             seed=0)
    obs, _ = env.reset(seed=2)
    run = run_option(env, obs, option_to(make_options(stacking_quotient()), GOAL),
                     OracleClassifier(GRID), agent, make_rng(0), step_cap=10)
    assert run.steps == 2 and agent.env_steps == 2
    stored = agent.last_transitions(10)
    assert stored["actions"].tolist() == run.actions[:1]  # the pick (hand empty) only
    with pytest.raises(TransferError, match="'sometimes'"):
        TransferConfig(option_place_steps="sometimes")


def test_option_steps_enter_replay_and_the_dqn_learns_from_them(env) -> None:
    agent = DQNAgent.for_env(env, DQNConfig.tiny(batch_size=2, learning_starts=10_000, grid_hidden=16),
                             seed=0)
    obs, _ = env.reset(seed=2)
    run = run_option(env, obs, option_to(make_options(stacking_quotient()), GOAL),
                     OracleClassifier(GRID), agent, make_rng(0), step_cap=10, store_places=True)
    assert run.steps == 2
    stored = agent.last_transitions(10)
    assert len(stored["actions"]) == 2  # only the option's steps are in the buffer
    np.testing.assert_array_equal(stored["actions"], run.actions)  # plain action indices, no offset
    np.testing.assert_array_equal(stored["rewards"], run.rewards)
    assert stored["dones"].tolist() == [False, True]
    assert agent.env_steps == 2  # option steps count as the agent's env steps

    sampled = []
    original = agent.replay.sample

    def spy(*args, **kwargs):
        batch = original(*args, **kwargs)
        sampled.append(batch.actions.copy())
        return batch

    agent.replay.sample = spy
    before = [p.detach().clone() for p in agent.online.parameters()]
    loss = agent.learn_step()
    assert loss is not None and agent.grad_steps == 1
    assert set(sampled[0].tolist()) <= set(run.actions)
    assert any(not torch.equal(a, b) for a, b in zip(before, agent.online.parameters()))


def test_train_with_options_learns_option_values(env) -> None:
    clf = OracleClassifier(GRID)
    options = make_options(stacking_quotient())
    config = TransferConfig(steps=40, option_epsilon=0.5, option_step_cap=5,
                            dqn=DQNConfig.tiny(learning_starts=10_000, grid_hidden=16))
    agent = DQNAgent.for_env(env, config.dqn, seed=0)
    curve, values = train_with_options(env, agent, options, clf, config, seed=0)
    assert agent.env_steps >= 40 and len(curve.choices) == len(curve.successes) > 3
    goal = [i for i, o in enumerate(options) if o.target == GOAL][0]
    assert goal in curve.choices
    # the goal option always succeeds in 2 steps: its value moved toward 0.9 * 10
    assert 0.0 < values.values[goal] <= 9.0 + 1e-9
    chosen_goal = [s for s, c in zip(curve.successes, curve.choices) if c == goal]
    assert all(chosen_goal)
    # every step is counted; all but the option's places (one per reached goal option) are stored
    option_places = sum(1 for c, r in zip(curve.choices, values.outcomes["reached"]) if c == goal and r)
    assert len(agent.last_transitions(10_000)["actions"]) == agent.env_steps - option_places
    assert len(values.outcomes["steps"]) == len(curve.choices)
    usage = option_usage(curve.choices, values.outcomes["reached"], values.outcomes["steps"], curve.successes,
                         len(options))
    assert [u["choice"] for u in usage] == [*range(len(options)), "no option"]
    assert sum(u["episodes"] for u in usage) == len(curve.choices)
    assert sum(u["goals"] for u in usage) == sum(curve.successes)
    assert usage[goal]["reached"] == 1.0 and usage[goal]["mean_steps"] == 2.0
    assert usage[goal]["goals"] == usage[goal]["episodes"]


def test_an_options_run_resumed_from_its_checkpoint_ends_as_an_uninterrupted_one(env, tmp_path) -> None:
    """Killed after a checkpoint, a second call with the same path goes on from it: the same
    episodes, option values and weights as a run that was never stopped."""
    clf = OracleClassifier(GRID)
    options = make_options(stacking_quotient())
    config = TransferConfig(steps=90, option_epsilon=0.5, option_step_cap=5, stop_at_threshold=False,
                            dqn=DQNConfig.tiny(learning_starts=10, grid_hidden=16, checkpoint_interval=25))
    full_agent = DQNAgent.for_env(env, config.dqn, seed=3)
    full_curve, full_values = train_with_options(env, full_agent, options, clf, config, seed=3)

    class Killed(RuntimeError):
        pass

    path = tmp_path / "options.pt"

    def kill_once_checkpointed(_steps: int) -> None:
        if path.exists():
            raise Killed

    with pytest.raises(Killed):
        train_with_options(env, DQNAgent.for_env(env, config.dqn, seed=3), options, clf, config, seed=3,
                           progress=kill_once_checkpointed, checkpoint_path=path)
    agent = DQNAgent.for_env(env, config.dqn, seed=3)
    curve, values = train_with_options(env, agent, options, clf, config, seed=3, checkpoint_path=path)
    assert 0 < curve.episodes and curve.records == full_curve.records
    assert np.array_equal(values.values, full_values.values) and values.outcomes == full_values.outcomes
    assert agent.env_steps == full_agent.env_steps
    for a, b in zip(agent.online.parameters(), full_agent.online.parameters()):
        assert torch.equal(a, b)
    plain = tmp_path / "plain.pt"
    DQNAgent.for_env(env, config.dqn, seed=3).save_checkpoint(plain)
    with pytest.raises(TransferError, match="without an options run"):
        train_with_options(env, DQNAgent.for_env(env, config.dqn, seed=3), options, clf, config, seed=3,
                           checkpoint_path=plain)


def test_option_usage_counts_each_choice_and_refuses_ragged_records() -> None:
    usage = option_usage([0, 1, 1, 2], [True, False, True, False], [2, 10, 3, 0], [True, False, True, False], 2)
    assert usage == [
        {"choice": 0, "episodes": 1, "reached": 1.0, "mean_steps": 2.0, "goals": 1},
        {"choice": 1, "episodes": 2, "reached": 0.5, "mean_steps": 6.5, "goals": 1},
        {"choice": "no option", "episodes": 1, "reached": 0.0, "mean_steps": 0.0, "goals": 0},
    ]
    assert option_usage([], [], [], [], 1)[0] == {"choice": 0, "episodes": 0, "reached": None, "mean_steps": None,
                                                  "goals": 0}
    with pytest.raises(TransferError, match="3 choices, 2 reached"):
        option_usage([0, 0, 1], [True, True], [1, 1, 1], [True, True, True], 1)


def test_steps_to_threshold() -> None:
    curve = EpisodeLog.from_columns(end_steps=list(range(10, 110, 10)),
                                    successes=[False] * 4 + [True] * 6)
    assert steps_to_threshold(curve, window=5, threshold=0.8) == 80  # episodes 4..8: 4 of 5
    assert steps_to_threshold(curve, window=20, threshold=0.8) is None
    assert steps_to_threshold(EpisodeLog.from_columns(end_steps=[1, 2], successes=[False, False]), 2) is None


def test_the_options_agent_logs_every_step_of_an_episode(env) -> None:
    """What a rerun record of an options episode is made of: the option, its phase, the abstract state."""
    clf = OracleClassifier(GRID)
    options = make_options(stacking_quotient())
    config = TransferConfig(steps=30, option_epsilon=1.0, option_step_cap=5,
                            dqn=DQNConfig.tiny(learning_starts=10_000, grid_hidden=16))
    agent = DQNAgent.for_env(env, config.dqn, seed=0)
    steps = []
    curve, _ = train_with_options(env, agent, options, clf, config, seed=0, on_step=steps.append)
    assert len(steps) == agent.env_steps
    for episode, length in enumerate(curve.lengths):
        mine = [s for s in steps if s["episode"] == episode]
        assert len(mine) == length and {s["choice"] for s in mine} == {curve.choices[episode]}
    option_steps = [s for s in steps if s["phase"] == "option"]
    assert option_steps and all("option_reached" in s for s in option_steps)
    assert {s["abstract_state"] for s in steps} <= {EMPTY, HOLDING, GOAL, -1}
    assert all(s["block"] == int(s["proba"][s["action"]].argmax()) for s in steps)


def test_an_episode_budget_ends_options_and_plain_runs_at_that_many_episodes(env) -> None:
    from agents.transfer import train_plain

    clf = OracleClassifier(GRID)
    options = make_options(stacking_quotient())
    config = TransferConfig(steps=10_000, episodes=7, stop_at_threshold=False, option_step_cap=5,
                            dqn=DQNConfig.tiny(learning_starts=10_000, grid_hidden=16))
    curve, _ = train_with_options(env, DQNAgent.for_env(env, config.dqn, seed=0), options, clf, config, seed=0)
    assert curve.episodes == 7
    agent = DQNAgent.for_env(env, config.dqn, seed=0)
    plain = train_plain(env, agent, config, seed=0)
    assert plain.episodes == 7 and agent.env_steps < 10_000
    # the step budget still binds when it comes first
    short = TransferConfig(steps=12, episodes=1000, stop_at_threshold=False, dqn=config.dqn)
    agent = DQNAgent.for_env(env, config.dqn, seed=0)
    assert 1 <= train_plain(env, agent, short, seed=0).episodes < 1000 and agent.env_steps >= 12
    with pytest.raises(TransferError, match="episodes must be >= 1"):
        TransferConfig(episodes=0)
