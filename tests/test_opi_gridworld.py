"""End to end on the grid world (thesis 4.1): random-policy experience -> OPI with the CNN ->
quotient MDP -> a policy that stacks two pucks."""

from __future__ import annotations

import gymnasium
import numpy as np

import envs  # noqa: F401  (registers the gymnasium ids)
from abstraction.classifiers.cnn import CNNClassifier
from abstraction.classifiers.training import TrainConfig
from abstraction.opi import OPIConfig, online_partition_iteration
from abstraction.quotient import QuotientMDP, QuotientPolicy
from experiments.pipeline import random_transitions
from agents.quotient_agent import obs_batch
from sim.seeding import make_rng

GRID = 3
NUM_TRANSITIONS = 3000


def test_opi_partition_of_grid_stacking_gives_a_policy_that_reaches_the_goal() -> None:
    env = gymnasium.make("pucks/GridStack-v0", grid_size=GRID, num_pucks=2)
    data = random_transitions(env, NUM_TRANSITIONS, seed=0)
    assert data.dones.sum() >= 20  # random play reaches the goal now and then

    clf = CNNClassifier(GRID * GRID, TrainConfig(steps=150, batch_size=32, eval_every=50))
    result = online_partition_iteration(data, clf, OPIConfig(max_blocks=10, size_threshold=10))
    assert result.stop_reason == "converged"

    # reward respecting: every block has one reward
    for b in range(result.num_sa_blocks):
        assert np.ptp(data.rewards[result.sa_labels == b]) == 0.0
    quotient = QuotientMDP.from_opi(result, data.rewards)
    values = quotient.value_iteration(gamma=0.9)
    policy = QuotientPolicy(quotient, values)

    rng = make_rng(1)
    successes = 0
    for episode in range(100):
        o, _ = env.reset(seed=10_000 + episode)
        done = False
        while not done:
            action = int(policy.act(clf.predict_proba(obs_batch([o])), rng)[0])
            o, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
        successes += int(terminated)
    env.close()
    assert successes >= 95, f"quotient policy reached the goal in {successes}/100 episodes"
