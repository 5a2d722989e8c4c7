"""Blocks world (thesis 4.2): finite arrays, gymnasium env, OPI + tree, experiment script."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

from envs.blocks_world import (
    ENV_ID,
    NUM_ACTIONS,
    NUM_TASKS,
    BlocksWorldEnv,
    BlocksWorldError,
    blocks_world_arrays,
    blocks_world_mdp,
    task_goal,
)
from envs.registration import register_envs
from experiments.blocks_world import TrialConfig, run_trial
from abstraction.classifiers import TreeClassifier
from abstraction.exact import minimize
from abstraction.opi import OPIConfig, online_partition_iteration
from abstraction.quotient import QuotientMDP, QuotientPolicy, finite_q_values
from abstraction.transitions import Transitions


def test_state_space_and_goals() -> None:
    m = blocks_world_mdp(0)
    assert m.num_states == 120 and m.next_state.shape == (120, NUM_ACTIONS)
    for task in range(NUM_TASKS):
        m = blocks_world_mdp(task)
        pos, height = task_goal(task)
        goal = np.flatnonzero(m.terminal)
        assert len(goal) > 0
        assert all(len(m.stacks[g][pos]) > height and m.stacks[g][pos][height] == 0 for g in goal)
        d = m.steps_to_goal()
        assert np.all(np.isfinite(d))  # goal reachable from everywhere
        assert np.all(m.reward[m.terminal[m.next_state]] == 100) and np.all(m.reward[~m.terminal[m.next_state]] == -1)
    # harder tasks (focus higher up) need more steps, so the optimum earns less per step
    rates = [blocks_world_mdp(t).optimal_reward_per_step() for t in (0, 4, 8)]
    assert rates[0] > rates[1] > rates[2] > 20
    assert blocks_world_mdp(0).optimal_reward_per_step(0.2) < rates[0]


def test_optimal_policy_reward_matches_value_iteration() -> None:
    m = blocks_world_mdp(5)
    q = finite_q_values(m.next_state, m.reward, 0.95, m.terminal)
    greedy = np.nanargmax(np.where(m.terminal[:, None], 0, q), axis=1)
    # following the greedy policy reaches the goal in exactly steps_to_goal moves
    d = m.steps_to_goal()
    for s in np.flatnonzero(~m.terminal):
        k, cur = 0, s
        while not m.terminal[cur]:
            cur, k = m.next_state[cur, greedy[cur]], k + 1
        assert k == d[s]


def test_exact_minimisation_compresses_the_blocks_world() -> None:
    nxt, rew, term = blocks_world_arrays(0)
    res = minimize(nxt, rew, term)
    assert 2 < res.num_state_blocks < 40 and res.num_sa_blocks < nxt.size // 10


def test_env_steps_and_registration() -> None:
    register_envs()
    register_envs()  # idempotent
    env = gym.make(ENV_ID, task=3)
    obs, info = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    m = blocks_world_mdp(3)
    s = m.index_of(obs)
    obs2, r, term, trunc, info = env.step(4 * 0 + 1)
    assert m.index_of(obs2) == m.next_state[s, 1] and r in (-1.0, 100.0)
    assert set(info) >= {"action_succeeded", "is_goal"}
    raw = BlocksWorldEnv(task=0)
    raw.reset(seed=0)
    with pytest.raises(BlocksWorldError, match="16"):
        raw.step(16)
    with pytest.raises(BlocksWorldError, match="task"):
        BlocksWorldEnv(task=12)
    with pytest.raises(BlocksWorldError, match="failure_prob"):
        BlocksWorldEnv(failure_prob=1.0)
    flaky = BlocksWorldEnv(task=0, failure_prob=0.5)
    flaky.reset(seed=0)
    fails = 0
    for _ in range(400):
        s = flaky.state_index
        a = next(a for a in range(16) if blocks_world_mdp(0).next_state[s, a] != s)
        _, _, done, _, info = flaky.step(a)
        fails += not info["action_succeeded"]
        if done:
            flaky.reset()
    assert 120 < fails < 280


def test_opi_with_tree_solves_an_easy_task() -> None:
    task = 1
    env = BlocksWorldEnv(task)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    m = env.mdp
    rows = []
    for _ in range(12_000):
        s = env.state_index
        a = int(rng.integers(NUM_ACTIONS))
        _, r, done, _, info = env.step(a)
        rows.append((s, a, r, info["state_index"], done))
        if done:
            env.reset()
    s, a, r, n, d = (np.array(c) for c in zip(*rows))
    data = Transitions(m.features[s], a, r, m.features[n], d)
    out = online_partition_iteration(data, TreeClassifier(NUM_ACTIONS), OPIConfig(max_blocks=100))
    quotient = QuotientMDP.from_opi(out, data.rewards)
    policy = QuotientPolicy(quotient, quotient.value_iteration(0.95))
    proba = out.classifier.predict_proba(m.features)
    total, steps = 0.0, 2000
    env.reset(seed=1)
    for _ in range(steps):
        i = env.state_index
        _, rew, done, _, _ = env.step(int(policy.act(proba[i : i + 1], rng)[0]))
        total += rew
        if done:
            env.reset()
    assert total / steps > 0.9 * m.optimal_reward_per_step()


def test_trial_and_script_tiny(tmp_path) -> None:
    res = run_trial(0, TrialConfig(steps=400, rebuild_every=200), seed=3)
    assert res.rewards.shape == (400,) and len(res.num_sa_blocks) == 1
    from scripts.blocks_world import main

    out = tmp_path / "bw"
    summary = main(["--tiny", "--out", str(out), "--no-progress", "--seed", "2"])
    data = json.loads(out.with_suffix(".json").read_text())
    assert out.with_suffix(".png").stat().st_size > 1000
    assert data["mean_reward_per_step"] == summary["mean_reward_per_step"]
    assert data["optimal_reward_per_step"] == pytest.approx(blocks_world_mdp(0).optimal_reward_per_step(), rel=0.5)
    assert max(data["mean_reward_per_step"]) <= max(data["optimal_reward_per_step_by_task"].values()) + 60
    assert not list(tmp_path.glob("*.tmp*"))
