"""agents.reference: the floor and ceiling policies play the quotient policy's evaluation episodes."""

from __future__ import annotations

import pytest

from agents.quotient_agent import evaluation_seeds
from agents.reference import ReferencePolicyError, evaluate_reference
from envs.task_table import TaskSpec


@pytest.fixture(scope="module")
def env():
    e = TaskSpec("stack", num_pucks=2, resolution=32).make()
    yield e
    e.close()


def test_scripted_solver_is_the_ceiling_and_random_the_floor(env):
    scripted = evaluate_reference(env, "scripted", episodes=5, seed=3)
    random = evaluate_reference(env, "random", episodes=5, seed=3)
    assert scripted.success_rate == 1.0 and scripted.mean_reward == 10.0
    assert random.mean_reward < scripted.mean_reward
    again = evaluate_reference(env, "random", episodes=5, seed=3)
    assert again.returns == random.returns and again.lengths == random.lengths  # same seed, same result


def test_reference_episodes_are_the_evaluation_episodes(env):
    seeds = evaluation_seeds(7, 3)
    assert len(set(seeds)) == 3 and seeds == evaluation_seeds(7, 3)
    assert evaluation_seeds(7, 4)[:3] == seeds  # more episodes extend the same list


@pytest.mark.parametrize("policy, episodes, needle", [("greedy", 3, "'greedy'"), ("random", 0, "0")])
def test_bad_reference_input_names_the_value(env, policy, episodes, needle):
    with pytest.raises(ReferencePolicyError, match=needle):
        evaluate_reference(env, policy, episodes=episodes, seed=0)
