"""The pixel path end to end at a small scale: experience -> DRN -> OPI -> quotient policy.

The 2-puck stack on the 0.448 m table at 48 px (9.3 mm a pixel), 1000 transitions (half of the
episodes scripted, the rest uniformly random), the DRN on the thesis's schedule in shape (momentum
SGD, lr 0.1 divided by 10 at one and two thirds, 200 steps), OPI with at most 10 blocks.
"""

from __future__ import annotations

import gymnasium as gym

import envs  # noqa: F401  (registers the gymnasium ids)
from abstraction.classifiers.training import TrainConfig
from abstraction.opi import OPIConfig
from agents.dqn import DQNConfig
from experiments.pipeline import CollectConfig, PartitionConfig, collect, partition


def test_drn_opi_quotient_policy_stacks_two_pucks() -> None:
    env = gym.make("pucks/Stack-v0", num_pucks=2, resolution=48)
    assert env.unwrapped.workspace.size == 0.448  # the table never shrinks with the resolution
    no_learning = DQNConfig(replay_capacity=1000, learning_starts=10**12, epsilon_start=1.0, epsilon_end=1.0,
                            device="cpu")
    data = collect(env, CollectConfig(steps=1000, num_transitions=1000, scripted_fraction=0.5, dqn=no_learning),
                   seed=0).transitions
    assert data.dones.sum() >= 20  # the scripted episodes reach the goal
    config = PartitionConfig(
        opi=OPIConfig(max_blocks=10, size_threshold=10, max_iterations=6),
        train=TrainConfig(steps=200, batch_size=64, optimizer="sgd", learning_rate=0.1, momentum=0.9,
                          weight_decay=1e-4, lr_milestones=(66, 133), eval_every=40, device="cpu"),
        eval_episodes=20)
    result = partition(data, env, config, seed=0)
    quotient = result.summary["quotient"]
    assert quotient["stop_reason"] != "max_iterations"
    # a block of goal-reaching placements with reward 10 exists, and the policy uses it
    assert any(a["reward"] == 10.0 for a in quotient["actions"])
    assert result.evaluation.success_rate >= 0.8, (quotient, result.evaluation.evaluation_summary())
