"""Precision parity: bf16 autocast learns what fp32 learns; weights and checkpoints stay fp32.

The grid-world DQN learning test in tests/test_dqn.py runs in fp32 and, where the CPU has bf16
matrix units (so that "auto" picks it), in bf16.

Never timings: the speed of each precision is measured by benchmarks/learning_speed.py.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import envs  # noqa: F401  (registers the gymnasium ids)
from abstraction.classifiers.drn import DRNClassifier
from abstraction.classifiers.training import TrainConfig, TrainingError, balanced_accuracy
from abstraction.compute import ComputeError, cpu_has_bf16_units, resolve_precision
from agents.dqn import DQNAgent, DQNConfig, DQNError, train_dqn
from tests.test_classifiers import env_states, take


def test_auto_precision_follows_the_hardware() -> None:
    expected = "bf16" if cpu_has_bf16_units() else "fp32"
    assert resolve_precision("auto", torch.device("cpu")) == expected
    assert resolve_precision("fp32", torch.device("cpu")) == "fp32"
    assert resolve_precision("bf16", torch.device("cpu")) == "bf16"
    with pytest.raises(ComputeError, match="fp16"):
        resolve_precision("fp16", torch.device("cpu"))
    with pytest.raises(DQNError, match="fp16"):
        DQNConfig(precision="fp16")
    with pytest.raises(TrainingError, match="fp16"):
        TrainConfig(precision="fp16")


def test_pixel_dqn_losses_stay_finite_in_bf16() -> None:
    env = gym.make("pucks/Stack-v0", num_pucks=2, resolution=56)
    config = DQNConfig.tiny(learning_starts=40, precision="bf16", replay_capacity=300)
    result = train_dqn(env, config, seed=0, steps=120)
    assert result.agent.grad_steps > 50 and np.isfinite(result.agent.last_loss)
    q = result.agent.q_values(env.reset(seed=0)[0])
    assert q.dtype == np.float32 and np.all(np.isfinite(q))


def test_checkpoint_written_under_bf16_loads_under_fp32_and_back(tmp_path) -> None:
    env = gym.make("pucks/Stack-v0", num_pucks=2, resolution=56)
    bf16 = DQNConfig.tiny(learning_starts=20, precision="bf16", replay_capacity=200)
    trained = train_dqn(env, bf16, seed=1, steps=60).agent
    path = tmp_path / "bf16.pt"
    trained.save_checkpoint(path)
    fp32 = DQNAgent.for_env(env, DQNConfig.tiny(learning_starts=20, precision="fp32", replay_capacity=200), seed=2)
    fp32.load_checkpoint(path)
    for a, b in zip(trained.online.parameters(), fp32.online.parameters()):
        assert torch.equal(a, b)
    obs = env.reset(seed=3)[0]
    # the same weights score the same state alike in both precisions (bf16 keeps ~3 digits)
    assert np.allclose(trained.q_values(obs), fp32.q_values(obs), atol=0.05 * (1 + np.abs(fp32.q_values(obs)).max()))
    path2 = tmp_path / "fp32.pt"
    fp32.save_checkpoint(path2)
    again = DQNAgent.for_env(env, bf16, seed=4)
    again.load_checkpoint(path2)
    for a, b in zip(again.online.parameters(), fp32.online.parameters()):
        assert torch.equal(a, b)


def _stack_pairs(r: int = 56):
    """A fixed small dataset: 30 training states' on-puck (1) and off-puck (0) pixels, 10 held out."""
    states = env_states("pucks/Stack-v0", 40, seed=100, num_pucks=3, resolution=r)
    flat = states["heightmap"].reshape(40, -1) > 0
    rng = np.random.default_rng(0)
    s_idx, acts, labels = [], [], []
    for i in range(30):
        on = rng.choice(np.flatnonzero(flat[i]), 16)
        off = rng.choice(np.flatnonzero(~flat[i]), 48)
        s_idx += [i] * 64
        acts += [*on, *off]
        labels += [1] * 16 + [0] * 48
    return states, flat, take(states, np.array(s_idx)), np.array(acts), np.array(labels)


def _fitted_drn(data, steps: int, precision: str, eval_every: int) -> DRNClassifier:
    """A DRN fit on ``data`` (:func:`_stack_pairs`) in ``precision``, with the thesis's schedule in
    shape (momentum SGD, lr 0.1 divided by 10 at one and two thirds); fp32 weights either way."""
    states, _, train, acts, labels = data
    r = states["heightmap"].shape[-1]
    third = max(steps // 3, 1)
    clf = DRNClassifier(r * r, TrainConfig(steps=steps, batch_size=64, optimizer="sgd", learning_rate=0.1,
                                           lr_milestones=(third, 2 * third), momentum=0.9, weight_decay=1e-4,
                                           eval_every=eval_every, eval_batch_states=16,
                                           precision=precision, device="cpu"))
    clf.fit(train, acts, labels, 2, seed=0)
    assert clf.precision == precision
    assert all(p.dtype == torch.float32 for p in clf.model.parameters())
    return clf


# Without bf16 matrix units bf16 is emulated: about 10x an fp32 DRN step on an AVX2 core (11 s
# against 1.1 s at 56 px, batch 64, measured 2026-12-21), and "auto" never picks it there.
@pytest.mark.skipif(not cpu_has_bf16_units(),
                    reason="bf16 is emulated on this CPU (about 10x fp32) and never what auto picks; "
                           "test_drn_bf16_steps_track_fp32 checks its arithmetic here")
def test_drn_balanced_accuracy_agrees_across_precisions() -> None:
    """The same DRN fit on a fixed small dataset: held-out balanced accuracy within 2 points,
    both runs converged (150 steps)."""
    data = _stack_pairs(56)
    states, flat = data[0], data[1]
    scores = {}
    for precision in ("fp32", "bf16"):
        clf = _fitted_drn(data, 150, precision, eval_every=25)
        assert np.all(np.isfinite(clf.train_report.history[-1][2]))  # mean training loss
        pred = clf.predict_proba(take(states, slice(30, 40))).argmax(-1)
        scores[precision] = balanced_accuracy(flat[30:].astype(int).ravel(), pred.ravel())
    assert scores["fp32"] >= 0.95 and scores["bf16"] >= 0.95, scores
    assert abs(scores["fp32"] - scores["bf16"]) <= 0.02, scores


def test_drn_bf16_steps_track_fp32() -> None:
    """On every CPU: the same first 8 DRN steps (same init, same batches) in bf16 autocast and in
    fp32 give mean training losses within 5% of each other, and fp32 weights in both."""
    data = _stack_pairs(56)
    losses = {}
    for precision in ("fp32", "bf16"):
        history = _fitted_drn(data, 8, precision, eval_every=4).train_report.history
        losses[precision] = np.array([h[2] for h in history])
    assert losses["fp32"].shape == (2,) and np.all(np.isfinite(losses["bf16"]))
    assert np.allclose(losses["bf16"], losses["fp32"], rtol=0.05), losses


@pytest.mark.parametrize("setting", ["auto", "fp32", "bf16"])
def test_unpickled_classifier_resolves_its_precision_on_this_machine(setting: str) -> None:
    import pickle

    here = resolve_precision(setting, torch.device("cpu"))
    clf = DRNClassifier(16 * 16, TrainConfig(steps=1, precision=setting))
    # as if pickled on a machine whose "auto" resolves the other way
    clf.precision = "fp32" if here == "bf16" else "bf16"
    loaded = pickle.loads(pickle.dumps(clf))
    assert loaded.precision == here
    assert loaded.config.precision == setting
