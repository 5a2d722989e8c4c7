"""Gymnasium contract, determinism and bad input of the puck-world envs (kinematic executor)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import envs  # noqa: F401  (registers the gymnasium ids)
from sim import rules
from envs.task_table import PUCK_IDS
from sim.tasks import TaskError
from skills.executor import ExecutorError


def test_blocks_world_check_env():
    env = gym.make("blocks/Wolfe-v0", task=5)
    check_env(env.unwrapped)


def test_every_project_id_is_checked():
    ours = {i for i in gym.registry if i.startswith(("pucks/", "blocks/"))}
    assert ours == set(PUCK_IDS) | {"blocks/Wolfe-v0"}


@pytest.mark.parametrize("env_id", sorted(PUCK_IDS))
def test_check_env(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=0)
    assert obs["heightmap"].dtype == np.float32
    assert obs["holding"] == 0
    assert {"action_succeeded", "is_goal", "puck_poses"} <= set(info)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3


def rollout(env_id, seed, steps=60):
    env = gym.make(env_id)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    trace = [obs["heightmap"].copy()]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        trace.append((obs["heightmap"].copy(), obs["holding"], r, term, trunc))
        if term or trunc:
            obs, _ = env.reset()
            trace.append(obs["heightmap"].copy())
    return trace


def _same(a, b):
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


@pytest.mark.parametrize("env_id", ["pucks/Stack-v0", "pucks/GridStack-v0"])
def test_same_seed_same_episode(env_id):
    a, b = rollout(env_id, 7), rollout(env_id, 7)
    assert len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    c = rollout(env_id, 8)
    assert not np.array_equal(a[0], c[0])


def test_reset_never_goal_nor_overlapping():
    for env_id in sorted(PUCK_IDS):
        env = gym.make(env_id)
        for seed in range(30):
            _, info = env.reset(seed=seed)
            assert not info["is_goal"]
            rules.check_invariants(env.unwrapped.state, env.unwrapped.workspace)


def test_goal_reward_and_termination():
    from agents.scripted import scripted_action

    env = gym.make("pucks/Stack-v0")
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    rewards = []
    for _ in range(20):
        _, r, term, trunc, info = env.step(scripted_action(env, rng))
        rewards.append(r)
        if term:
            break
    assert term and info["is_goal"] and rewards[-1] == 10.0 and sum(rewards[:-1]) == 0.0


def test_truncation_after_max_steps():
    env = gym.make("pucks/Stack-v0", max_steps=5)
    env.reset(seed=0)
    corner = 0  # pixel (0, 0): a pick there is a no-op (pucks never reach the corner pixel)
    flags = [env.step(corner)[3] for _ in range(5)]
    assert flags == [False] * 4 + [True]


def test_bad_action_names_value():
    env = gym.make("pucks/Stack-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="12544"):
        env.step(112 * 112)
    with pytest.raises(ValueError, match="-1"):
        env.step(-1)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"num_pucks": 60}, "num_pucks=60"),
        ({"radius_range": (0.04, 0.03)}, r"\(0.04, 0.03\)"),
        ({"radius_range": (0.0, 0.0)}, r"\(0.0, 0.0\)"),
        ({"num_pucks": 1}, "num_pucks"),
    ],
)
def test_bad_config_names_value(kwargs, match):
    with pytest.raises(TaskError, match=match):
        gym.make("pucks/Stack-v0", **kwargs)


def test_unknown_executor_names_value():
    with pytest.raises(ExecutorError, match="'teleport'"):
        gym.make("pucks/Stack-v0", executor="teleport")


def test_unknown_task_names_value():
    with pytest.raises(TaskError, match="'tower5'"):
        gym.make("pucks/Stack-v0", task="tower5")


def test_every_spelling_of_a_task_resolves_through_the_one_table() -> None:
    from envs.task_table import TASKS, TaskSpec, UnknownTaskError, env_id_for

    for entry in TASKS:
        spellings = {entry.env_id, entry.alias, entry.alias.replace("-", "_")}
        assert {env_id_for(s) for s in spellings} == {entry.env_id}
        assert TaskSpec(entry.alias).env_id == entry.env_id
    with pytest.raises(UnknownTaskError, match="nosuchtask"):
        env_id_for("nosuchtask")
