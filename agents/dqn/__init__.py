"""Fully convolutional DQN (thesis 4.3) with prioritized replay, checkpoints and a training loop.

One concept per module:

* :mod:`agents.dqn.config` -- :class:`DQNConfig` (hyperparameters, the thesis presets) and the
  errors (:class:`DQNError`, :class:`CheckpointMismatchError`).
* :mod:`agents.dqn.network` -- :class:`FCQNetwork` (conv trunk, pixel Q-maps or grid head) and
  :class:`ActionSpec` (the action layout it fits).
* :mod:`agents.dqn.branch_network` -- :class:`BranchQNetwork`, the original grid-world DQN's
  network (``grid_network='branch'``).
* :mod:`agents.dqn.agent` -- :class:`DQNAgent`: acting, replay and learning.
* :mod:`agents.dqn.checkpoint` -- the checkpoint format, writing and reading it, and the
  mismatch checks.
* :mod:`agents.dqn.train` -- :func:`train_dqn`, the one training loop (also behind the mixed
  scripted/DQN collection and the transfer baselines), and :func:`evaluate`.

Everything is importable from ``agents.dqn``.
"""

from agents.dqn.agent import DQNAgent, q_network
from agents.dqn.branch_network import BranchQNetwork
from agents.dqn.checkpoint import CHECKPOINT_FORMAT, CHECKPOINT_VERSION
from agents.dqn.config import CheckpointError, CheckpointMismatchError, DQNConfig, DQNError
from agents.dqn.network import ActionSpec, FCQNetwork
from agents.dqn.train import DQNResult, EpisodeStats, evaluate, play_training_episode, train_dqn

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "ActionSpec",
    "BranchQNetwork",
    "CheckpointError",
    "CheckpointMismatchError",
    "DQNAgent",
    "DQNConfig",
    "DQNError",
    "DQNResult",
    "EpisodeStats",
    "FCQNetwork",
    "evaluate",
    "play_training_episode",
    "q_network",
    "train_dqn",
]
