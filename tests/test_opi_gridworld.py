"""End to end on the grid world (thesis 4.1): random-policy experience -> OPI with the CNN ->
quotient MDP -> a policy that stacks two pucks."""

from __future__ import annotations

import gymnasium
import numpy as np

import sim  # noqa: F401  (registers the gymnasium ids)
from abstraction.classifiers.cnn import CNNClassifier
from abstraction.classifiers.training import TrainConfig
from abstraction.opi import OPIConfig, online_partition_iteration
from abstraction.quotient import QuotientMDP, QuotientPolicy
from abstraction.transitions import Transitions
from sim.seeding import make_rng

GRID = 3
NUM_TRANSITIONS = 3000


def as_batch(observations: list[dict]) -> dict[str, np.ndarray]:
    """Observations as a compact state batch (uint16 millimetres, as a replay buffer stores them)."""
    return {
        "heightmap": np.round(np.stack([o["heightmap"] for o in observations]) * 1000).astype(np.uint16),
        "holding": np.array([o["holding"] for o in observations], dtype=np.int8),
    }


def random_experience(env: gymnasium.Env, n: int, seed: int) -> Transitions:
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
            obs.append(o)
            acts.append(a)
            rews.append(r)
            nxt.append(o2)
            dones.append(terminated)  # a time-limit truncation is not terminal
            o, done = o2, terminated or truncated
    return Transitions(as_batch(obs), np.array(acts), np.array(rews), as_batch(nxt), np.array(dones))


def test_opi_partition_of_grid_stacking_gives_a_policy_that_reaches_the_goal() -> None:
    env = gymnasium.make("pucks/GridStack-v0", grid_size=GRID, num_pucks=2)
    data = random_experience(env, NUM_TRANSITIONS, seed=0)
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
            action = int(policy.act(clf.predict_proba(as_batch([o])), rng)[0])
            o, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
        successes += int(terminated)
    env.close()
    assert successes >= 95, f"quotient policy reached the goal in {successes}/100 episodes"
