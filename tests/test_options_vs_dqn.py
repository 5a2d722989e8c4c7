"""benchmarks.options_vs_dqn on a tiny budget: both agents run, the oracle's options reach the goal."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmarks.options_vs_dqn import GridOracle, main, run, stacking_quotient


def test_the_script_runs_both_agents_and_counts_their_goals(capsys) -> None:
    rows = main(["--grid", "3", "--pucks", "2", "--steps", "60", "--seeds", "1"])
    assert [r["method"] for r in rows] == ["options", "dqn"]
    for r in rows:
        assert 0 <= r["goals"] <= r["episodes"] and 0.0 <= r["last50"] <= 1.0
    # the oracle's goal option makes the 2-stack itself: options reach the goal in most episodes
    assert rows[0]["goals"] >= rows[0]["episodes"] // 2
    assert re.search(r"^options +seed 0: ", capsys.readouterr().out, re.M)


def test_bad_sizes_are_refused(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["--grid", "1"])
    assert "grid=1" in capsys.readouterr().err


def test_the_oracle_quotient_is_the_two_stack_one() -> None:
    q = stacking_quotient()
    assert q.num_states == 3 and q.num_blocks == 4 and GridOracle(3).num_actions == 9
    assert callable(run)


def _pixel_env(pucks: int = 3):
    from benchmarks.options_vs_dqn import make_env

    return make_env(None, 32, pucks)


@settings(max_examples=3)
@given(st.integers(0, 10_000))
def test_the_rule_oracle_labels_every_pixel_as_the_env_executes_it(seed: int) -> None:
    """Each label is checked against what the env does with that action from that state."""
    from benchmarks.options_vs_dqn import PICK, PLACE_ON_PUCK, PLACE_ON_TABLE, Labelled, RuleOracle

    env = _pixel_env()
    oracle = RuleOracle(int(env.action_space.n))
    labelled = Labelled(env, oracle)
    obs, _ = labelled.reset(seed=seed)
    u = env.unwrapped
    for holding in (False, True):
        start = u.state.copy()
        labels = oracle.predict_proba({"heightmap": obs["heightmap"][None],
                                       "holding": np.array([obs["holding"]])})[0].argmax(axis=1)
        for action in range(int(env.action_space.n)):
            env.reset(options={"state": start})
            held = u.state.held
            _, _, _, _, info = env.step(action)
            ok = info["action_succeeded"]
            if not holding:
                assert (labels[action] == PICK) == ok, action
            elif labels[action] == PLACE_ON_PUCK:
                assert ok and u.state.levels[held] > 0, action
            elif labels[action] == PLACE_ON_TABLE:
                assert ok and u.state.levels[held] == 0, action
            else:
                assert not ok, action
        assert (labels == PICK).any() if not holding else (labels == PLACE_ON_PUCK).any()
        if not holding:  # now hold a puck
            env.reset(options={"state": start})
            obs, *_ = labelled.step(int(np.flatnonzero(labels == PICK)[0]))
            assert obs["holding"] == 1
    env.close()


def test_the_rule_oracle_refuses_observations_it_was_not_shown() -> None:
    from benchmarks.options_vs_dqn import RuleOracle

    env = _pixel_env()
    obs, _ = env.reset(seed=0)
    with pytest.raises(KeyError, match="never showed"):
        RuleOracle(int(env.action_space.n)).predict_proba({"heightmap": obs["heightmap"][None],
                                                           "holding": np.array([0])})
    env.close()


def test_the_pixel_world_runs_both_option_kinds_and_writes_json(tmp_path, capsys) -> None:
    out = tmp_path / "runs.json"
    rows = main(["--resolution", "32", "--pucks", "2", "--steps", "60", "--methods", "options,block_options",
                 "--out", str(out)])
    assert [r["method"] for r in rows] == ["options", "block_options"]
    for r in rows:  # the 2-stack option reaches the goal by itself
        assert r["goals"] >= r["episodes"] // 2 and len(r["option_values"]) in (4, 5)
    saved = json.loads(out.read_text())
    assert saved["resolution"] == 32 and [r["goals"] for r in saved["runs"]] == [r["goals"] for r in rows]
    with pytest.raises(SystemExit):
        main(["--resolution", "32", "--methods", "options,nope"])
    assert "nope" in capsys.readouterr().err


def test_options_reach_the_goal_sooner_than_the_dqn_from_scratch() -> None:
    """Item 0's small-scale check: with the exact 2-stack quotient's options (3 x 3 grid, 2 pucks,
    200 steps, seed 0) the options agent reaches an 80% window and the DQN from scratch does not.
    (Measured on seeds 0-2: options 68 / 6 / 64 goal episodes, the DQN 8 / 6 / 4.)"""
    options, dqn = main(["--grid", "3", "--pucks", "2", "--steps", "200", "--seeds", "1"])
    assert options["method"] == "options" and dqn["method"] == "dqn"
    assert options["first_80"] is not None and dqn["first_80"] is None
    assert options["goals"] > 2 * dqn["goals"]


def test_a_three_puck_source_partition_labels_as_the_env_executes() -> None:
    """The exact partition of the 3-puck component task, through ReferenceOracle: along a
    scripted component episode, every action it puts in a rewarding block reaches the
    component goal when executed, every other known action does not, and the last step has one."""
    from agents.scripted import scripted_action
    from benchmarks.options_vs_dqn import Labelled, ReferenceOracle, reference_source
    from envs.task_table import TaskSpec
    from sim.seeding import make_rng

    source = TaskSpec("component", num_pucks=3, resolution=32).make()
    reference = reference_source("component", _pixel_env(), 32, 3, states=60)
    rewarding = np.flatnonzero(reference.quotient.block_reward > 0)
    assert reference.quotient.terminal.any() and len(rewarding) >= 1
    oracle = ReferenceOracle(int(source.action_space.n), reference)
    labelled = Labelled(source, oracle)
    obs, _ = labelled.reset(seed=3)
    u, rng, found = source.unwrapped, make_rng(0), False
    for _ in range(12):
        start = u.state.copy()
        proba = oracle.predict_proba({"heightmap": obs["heightmap"][None], "holding": np.array([obs["holding"]])})[0]
        known = proba.max(axis=1) == 1.0
        labels = proba.argmax(axis=1)
        goal_actions = np.flatnonzero(known & np.isin(labels, rewarding))
        others = np.flatnonzero(known & ~np.isin(labels, rewarding))
        checked = np.concatenate([goal_actions, rng.choice(others, size=min(48, len(others)), replace=False)])
        for action in checked.tolist():
            source.reset(options={"state": start})
            *_, info = source.step(action)
            assert u.task.is_goal(u.state) == (action in goal_actions), action
        found |= len(goal_actions) > 0
        source.reset(options={"state": start})
        obs, _, terminated, truncated, _ = labelled.step(scripted_action(source, rng))
        if terminated or truncated:
            break
    assert found and terminated
    assert 0 <= oracle.unknown_actions <= oracle.labelled_actions
    source.close()


def test_the_reference_oracle_gives_an_unknown_pair_a_uniform_row() -> None:
    from types import SimpleNamespace

    from benchmarks.options_vs_dqn import ReferenceOracle

    env = _pixel_env()
    obs, _ = env.reset(seed=0)
    labels = np.arange(int(env.action_space.n)) % 4 - 1  # -1, 0, 1, 2, -1, ...
    reference = SimpleNamespace(num_blocks=3, label_map=lambda state: labels.copy())
    oracle = ReferenceOracle(int(env.action_space.n), reference)
    oracle.show(env, obs)
    proba = oracle.predict_proba({"heightmap": obs["heightmap"][None], "holding": np.array([obs["holding"]])})[0]
    unknown = labels < 0
    assert np.allclose(proba[unknown], 1 / 3) and (proba[~unknown].argmax(axis=1) == labels[~unknown]).all()
    assert oracle.unknown_actions == int(unknown.sum()) and oracle.labelled_actions == len(labels)
    env.close()


def test_a_three_puck_source_runs_in_the_pixel_world_only(capsys) -> None:
    rows = main(["--resolution", "32", "--pucks", "3", "--steps", "40", "--methods", "options",
                 "--source", "component", "--reference-states", "30"])
    (r,) = rows
    assert r["source"] == "component" and r["num_options"] >= 2 and 0.0 <= r["unknown_action_share"] <= 1.0
    assert r["confidence_threshold"] == 0.5  # unknown pairs' uniform rows stay out of projection and acting
    assert r["reference_blocks"] >= r["num_options"] - 1
    with pytest.raises(SystemExit):
        main(["--grid", "4", "--source", "component"])
    assert "--source component needs the pixel world" in capsys.readouterr().err


def test_a_three_puck_source_transfers_to_another_target_in_the_pixel_world(capsys) -> None:
    (r,) = main(["--resolution", "32", "--pucks", "3", "--steps", "40", "--methods", "options",
                 "--source", "stack", "--target", "stairs", "--reference-states", "30"])
    assert r["source"] == "stack" and r["target"] == "stairs" and r["num_options"] >= 2
    with pytest.raises(SystemExit):
        main(["--grid", "4", "--target", "stairs"])
    assert "--target stairs needs the pixel world" in capsys.readouterr().err


def test_a_checkpointed_run_ends_as_a_plain_one_and_leaves_no_checkpoint(tmp_path) -> None:
    args = ["--resolution", "32", "--pucks", "3", "--steps", "60", "--methods", "options", "--source", "component",
            "--reference-states", "30"]
    (plain,) = main(args)
    (saved,) = main([*args, "--checkpoint-dir", str(tmp_path / "ckpt"), "--out", str(tmp_path / "r.json")])
    assert saved["curve"] == plain["curve"] and saved["option_values"] == plain["option_values"]
    assert list((tmp_path / "ckpt").iterdir()) == []
    assert json.loads((tmp_path / "r.json").read_text())["command"]["checkpoint_dir"] == str(tmp_path / "ckpt")
