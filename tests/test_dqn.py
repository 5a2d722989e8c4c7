"""FC-DQN: network shapes, learning the 2x2 grid world, exact resume, checkpoint errors."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import envs  # noqa: F401  (registers the gymnasium ids)
from abstraction.compute import resolve_precision
from agents.dqn import (
    ActionSpec,
    CheckpointError,
    CheckpointMismatchError,
    DQNAgent,
    DQNConfig,
    EpisodeStats,
    FCQNetwork,
    evaluate,
    train_dqn,
)


def _grid_env() -> gym.Env:
    return gym.make("pucks/GridStack-v0", num_pucks=2, grid_size=2)


class _StopAt80:
    """A training callback that stops the run at its first 50-episode window of >= 80% goals."""

    def __init__(self) -> None:
        self.successes: list[bool] = []

    def __call__(self, stats: EpisodeStats) -> bool:
        self.successes.append(stats.success)
        return self.reached()

    def reached(self) -> bool:
        return len(self.successes) >= 50 and float(np.mean(self.successes[-50:])) >= 0.8

    def last50(self) -> str:
        return f"{np.mean(self.successes[-50:]):.0%} of the last 50 episodes"


def test_pixel_network_shapes_and_hand_selection() -> None:
    spec = ActionSpec(112, 112 * 112, None)
    net = FCQNetwork(spec, height_scale=50.0)
    hm = torch.zeros(3, 112, 112, dtype=torch.uint8)
    hm[:, 40:60, 40:60] = 20
    assert net.trunk(hm[:, None].float()).shape[-2:] == (14, 14)  # R/8
    q_empty = net(hm, torch.zeros(3, dtype=torch.long))
    q_full = net(hm, torch.ones(3, dtype=torch.long))
    assert q_empty.shape == (3, 112 * 112)
    maps = net.head(net.trunk(hm[:, None].float() * net.input_scale))
    up = torch.nn.functional.interpolate(maps, size=(112, 112), mode="bilinear")
    assert torch.allclose(q_empty, up[:, 0].flatten(1), atol=1e-6)
    assert torch.allclose(q_full, up[:, 1].flatten(1), atol=1e-6)


def test_grid_network_shapes() -> None:
    spec = ActionSpec(84, 9, 3)
    net = FCQNetwork(spec, height_scale=50.0, grid_hidden=16)
    q = net(torch.zeros(5, 84, 84, dtype=torch.uint8), torch.tensor([0, 1, 0, 1, 1]))
    assert q.shape == (5, 9)
    with pytest.raises(ValueError, match="C\\*C"):
        ActionSpec(84, 10, 3)


def test_spec_from_env_and_act() -> None:
    env = _grid_env()
    agent = DQNAgent.for_env(env, DQNConfig.tiny(), seed=0)
    assert agent.spec == ActionSpec(56, 4, 2)
    obs, _ = env.reset(seed=0)
    q = agent.q_values(obs)
    assert q.shape == (4,) and agent.act(obs, 0.0) == int(np.argmax(q))
    assert {agent.act(obs, 1.0) for _ in range(200)} == {0, 1, 2, 3}


# fp32, and the precision "auto" runs in on this machine: bf16 where the CPU has bf16 matrix
# units. Elsewhere bf16 is emulated (2.3x slower than fp32 on an AVX-512 core, about 10x on an
# AVX2 one; never the default), and its learning path is covered by tests/test_precision.py
# (finite losses, checkpoints, DRN steps against fp32; the DRN parity fit where bf16 is native).
_LEARNING_PRECISIONS = sorted({"fp32", resolve_precision("auto", torch.device("cpu"))})


@pytest.mark.parametrize("precision", _LEARNING_PRECISIONS)
def test_learns_grid_two_puck_stack(precision: str) -> None:
    """2x2 grid, 2 pucks: >= 90% greedy success after 1000 env steps (seed 0), in each precision
    this machine uses (weights stay fp32 under bf16 autocast; the loss stays finite)."""
    env = _grid_env()
    config = DQNConfig.tiny(exploration_steps=500, learning_starts=100, precision=precision)
    result = train_dqn(env, config, seed=0, steps=1000)
    assert result.env_steps >= 1000 and not result.stopped_early
    assert result.agent.precision == precision
    assert all(p.dtype == torch.float32 for p in result.agent.online.parameters())
    assert result.agent.last_loss is not None and np.isfinite(result.agent.last_loss)
    scores = evaluate(result.agent, env, episodes=100, seed=123)
    assert scores.success_rate >= 0.9, scores.evaluation_summary()


def test_push_external_transitions_and_export() -> None:
    env = _grid_env()
    agent = DQNAgent.for_env(env, DQNConfig.tiny(), seed=0)
    obs, _ = env.reset(seed=1)
    for action in range(4):  # option steps enter replay as ordinary cell actions
        nxt, reward, terminated, truncated, _ = env.step(action)
        agent.push(obs, action, reward, nxt, terminated, truncated)
        obs = nxt
    out = agent.last_transitions(3)
    assert out["actions"].tolist() == [1, 2, 3]
    assert out["states"]["heightmap"].shape == (3, 56, 56)
    assert out["states"]["heightmap"].dtype == np.uint8
    assert out["states"]["holding"].dtype == np.int8
    assert agent.env_steps == 0  # push does not count steps or learn
    with pytest.raises(ValueError, match="outside Discrete"):
        agent.push(obs, 4, 0.0, obs, False)


def _snapshot(agent: DQNAgent) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in agent.online.state_dict().items()}


def test_resume_equals_uninterrupted(tmp_path: Path) -> None:
    config = DQNConfig.tiny(learning_starts=50, checkpoint_interval=100, exploration_steps=200)
    steps = 300
    full = train_dqn(_grid_env(), config, seed=7, steps=steps)

    class Crash(RuntimeError):
        pass

    ckpt = tmp_path / "run.pt"
    seen: list[EpisodeStats] = []

    def crash_after_checkpoint(stats: EpisodeStats) -> None:
        seen.append(stats)
        if stats.env_steps > 180:  # a checkpoint exists (>= 100 steps), and progress since
            raise Crash

    with pytest.raises(Crash):
        train_dqn(_grid_env(), config, seed=7, steps=steps, checkpoint_path=ckpt,
                  callback=crash_after_checkpoint)
    assert ckpt.is_file()
    resumed = train_dqn(_grid_env(), config, seed=7, steps=steps, checkpoint_path=ckpt)
    assert resumed.agent.grad_steps == full.agent.grad_steps > 0
    assert resumed.history == full.history
    a, b = _snapshot(full.agent), _snapshot(resumed.agent)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert np.array_equal(full.agent.replay.probabilities(), resumed.agent.replay.probabilities())
    assert full.agent.rng.random() == resumed.agent.rng.random()


def test_incompatible_checkpoint_raises(tmp_path: Path) -> None:
    grid = DQNAgent(ActionSpec(56, 4, 2), DQNConfig.tiny(), seed=0)
    path = tmp_path / "grid.pt"
    grid.save_checkpoint(path)
    with pytest.raises(CheckpointMismatchError, match="kind is 'grid' there but 'pixel' here"):
        DQNAgent(ActionSpec(56, 56 * 56, None), DQNConfig.tiny(), seed=0).load_checkpoint(path)
    with pytest.raises(CheckpointMismatchError, match="resolution is 56 there but 84 here"):
        DQNAgent(ActionSpec(84, 4, 2), DQNConfig.tiny(), seed=0).load_checkpoint(path)
    with pytest.raises(CheckpointMismatchError, match="num_actions is 4 there but 9 here"):
        DQNAgent(ActionSpec(56, 9, 3), DQNConfig.tiny(), seed=0).copy_weights_from(path)
    with pytest.raises(CheckpointMismatchError, match="replay_capacity"):
        DQNAgent(ActionSpec(56, 4, 2), DQNConfig.tiny(replay_capacity=50), seed=0).load_checkpoint(path)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="could not be read"):
        grid.load_checkpoint(bad)
    with pytest.raises(CheckpointError, match="does not exist"):
        grid.load_checkpoint(tmp_path / "missing.pt")
    future = tmp_path / "future.pt"
    torch.save({**torch.load(path, weights_only=True), "version": 99}, future)
    with pytest.raises(CheckpointError, match="format version 99, this code reads version 1"):
        grid.load_checkpoint(future)
    torch.save({"format": "another"}, future)
    with pytest.raises(CheckpointError, match="is not an FC-DQN checkpoint"):
        grid.load_checkpoint(future)


def test_copy_weights_keeps_counters(tmp_path: Path) -> None:
    src = DQNAgent(ActionSpec(56, 4, 2), DQNConfig.tiny(), seed=1)
    dst = DQNAgent(ActionSpec(56, 4, 2), DQNConfig.tiny(), seed=2)
    dst.env_steps = 5
    dst.copy_weights_from(src)
    a, b, t = _snapshot(src), _snapshot(dst), dst.target.state_dict()
    assert all(torch.equal(a[k], b[k]) and torch.equal(a[k], t[k]) for k in a)
    assert dst.env_steps == 5 and len(dst.replay) == 0
    # only the network's layout must agree: a target with a larger replay and another optimiser
    # takes the weights (Table 4.1's shared-weights runs: a 10k source replay, a 30k target one),
    # from the agent, its weights_state() and a checkpoint file alike
    path = tmp_path / "src.pt"
    src.save_checkpoint(path)
    for other in (src, src.weights_state(), path):
        big = DQNAgent(ActionSpec(56, 4, 2), DQNConfig.tiny(replay_capacity=3000, optimizer="sgd"), seed=3)
        big.copy_weights_from(other)
        assert all(torch.equal(a[k], _snapshot(big)[k]) for k in a)
    with pytest.raises(CheckpointMismatchError, match="grid_hidden is 64 there but 32 here"):
        DQNAgent(ActionSpec(56, 4, 2), DQNConfig.tiny(grid_hidden=32), seed=0).copy_weights_from(src)
    with pytest.raises(ValueError, match="learning_rate"):
        train_dqn(_grid_env(), DQNConfig.tiny(learning_rate=0.5), seed=0, steps=1, agent=dst)


def test_pixel_env_training_smoke(tmp_path: Path) -> None:
    """The pixel path end to end: Stack env at 48 px, a few updates, checkpoint, export."""
    env = gym.make("pucks/Stack-v0", num_pucks=2, resolution=48)
    config = DQNConfig.tiny(learning_starts=10, batch_size=8, replay_capacity=100)
    result = train_dqn(env, config, seed=0, steps=30, checkpoint_path=tmp_path / "px.pt")
    agent = result.agent
    assert agent.spec == ActionSpec(48, 48 * 48, None) and agent.grad_steps > 0
    data = agent.last_transitions(1000)
    assert len(data["actions"]) == len(agent.replay) == result.env_steps
    assert data["actions"].max() < 48 * 48
    assert data["states"]["heightmap"].max() in (20, 40)  # 1 mm levels: one or two pucks high
    fresh = DQNAgent.for_env(env, config, seed=5)
    fresh.load_checkpoint(tmp_path / "px.pt")
    assert fresh.env_steps == result.env_steps


@pytest.mark.parametrize("resolution, grid", [(112, None), (56, None), (64, None), (112, 4)])
def test_q_of_actions_equals_the_upsampled_map_at_those_actions(resolution: int, grid: int | None) -> None:
    from agents.dqn import ActionSpec, FCQNetwork

    n = resolution**2 if grid is None else grid**2
    net = FCQNetwork(ActionSpec(resolution, n, grid), 50.0)
    gen = torch.Generator().manual_seed(0)
    hm = torch.randint(0, 60, (8, resolution, resolution), dtype=torch.uint8, generator=gen)
    hold = torch.randint(0, 2, (8,), generator=gen)
    actions = torch.randint(0, n, (8,), generator=gen)
    full = net(hm, hold).gather(1, actions[:, None]).squeeze(1)
    assert torch.allclose(net.q_of_actions(hm, hold, actions), full, atol=1e-6)


def _filled_agent(config: DQNConfig, resolution: int = 56, n: int = 64) -> DQNAgent:
    agent = DQNAgent(ActionSpec(resolution, resolution**2, None), config, seed=0)
    env = gym.make("pucks/Stack-v0", num_pucks=2, resolution=resolution)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(n):
        action = int(rng.integers(resolution**2))
        nxt, reward, terminated, truncated, _ = env.step(action)
        agent.push(obs, action, reward, nxt, terminated, truncated)
        obs = env.reset()[0] if terminated or truncated else nxt
    return agent


def test_summed_loss_steps_batch_size_times_the_mean() -> None:
    """The original minimises the vector of per-sample losses: its step is the mean's x B."""
    grads = {}
    for reduction in ("mean", "sum"):
        cfg = DQNConfig(loss_reduction=reduction, max_grad_norm=None, batch_size=32, precision="fp32",
                        device="cpu")
        agent = _filled_agent(cfg)
        agent.learn_step()  # the same seed samples the same batch from the same buffer
        grads[reduction] = torch.cat([p.grad.flatten() for p in agent.online.parameters()])
    assert grads["mean"].abs().max() > 0
    assert torch.allclose(grads["sum"], 32 * grads["mean"], rtol=1e-4, atol=1e-7)


def test_he_init_has_the_fan_in_variance_and_zero_biases() -> None:
    net = FCQNetwork(ActionSpec(112, 112 * 112, None), 50.0, init="he")
    conv = net.trunk[2]  # 64 x 32 x 8 x 8
    fan_in = conv.weight[0].numel()
    assert conv.weight.std().item() == pytest.approx((2.0 / fan_in) ** 0.5, rel=0.1)
    assert all(float(m.bias.detach().abs().max()) == 0.0 for m in net.modules() if isinstance(m, torch.nn.Conv2d))
    with pytest.raises(ValueError, match="init"):
        DQNConfig(init="orthogonal")
    # Xavier (the original grid DQN's tf.contrib.layers default): Glorot-uniform, zero biases
    net = FCQNetwork(ActionSpec(112, 112 * 112, None), 50.0, init="xavier")
    conv = net.trunk[2]
    fan_out = conv.weight.shape[0] * conv.weight[0, 0].numel()
    assert conv.weight.std().item() == pytest.approx((2.0 / (fan_in + fan_out)) ** 0.5, rel=0.1)
    assert all(float(m.bias.detach().abs().max()) == 0.0 for m in net.modules() if isinstance(m, torch.nn.Conv2d))


def test_tie_break_noise_spreads_greedy_actions_over_a_flat_q_map() -> None:
    obs = gym.make("pucks/Stack-v0", num_pucks=2, resolution=56).reset(seed=0)[0]
    picks = {}
    for noise in (0.0, 0.01):
        agent = DQNAgent(ActionSpec(56, 56 * 56, None), DQNConfig(tie_break_noise=noise, device="cpu"), seed=0)
        for p in agent.online.head.parameters():  # a flat map: every pixel ties
            torch.nn.init.zeros_(p)
        picks[noise] = {agent.act(obs, epsilon=0.0) for _ in range(30)}
    assert picks[0.0] == {0}  # without noise the first pixel always wins
    assert len(picks[0.01]) > 20


def test_thesis_presets_follow_the_original() -> None:
    pixel, grid = DQNConfig.thesis_pixel(), DQNConfig.thesis_grid()
    assert (pixel.optimizer, pixel.learning_rate, pixel.momentum, pixel.loss_reduction, pixel.init,
            pixel.max_grad_norm, pixel.tie_break_noise, pixel.timeout_terminal, pixel.learning_starts) == (
        "sgd", 1e-4, 0.9, "sum", "he", None, 0.01, True, 60)
    assert (grid.optimizer, grid.learning_rate, grid.loss_reduction, grid.max_grad_norm, grid.clip_per_tensor,
            grid.priority_alpha, grid.grid_network, grid.init) == ("adam", 1e-4, "sum", 1.0, True, 0.0, "branch", "xavier")


def test_thesis_grid_preset_learns_the_grid_two_puck_stack() -> None:
    """The original's grid rule (Adam 1e-4, summed loss, per-tensor clip, tie-break, terminal
    time-outs), no optimiser substituted: a 3 x 3 grid, 2 pucks, reaches >= 80% of the last 50
    (epsilon-greedy) training episodes within 1500 env steps (epsilon over 750), seed 0; the run
    stops once they do. The 4 x 4 grid's curves over 3 seeds are in
    benchmarks/results/dqn_learning.json."""
    env = gym.make("pucks/GridStack-v0", num_pucks=2, grid_size=3)
    config = DQNConfig.thesis_grid(exploration_steps=750, beta_anneal_steps=1500, replay_capacity=1500,
                                   device="cpu")
    stop = _StopAt80()
    result = train_dqn(env, config, seed=0, steps=1500, callback=stop)
    assert result.stopped_early and stop.reached(), f"{stop.last50()} after {result.env_steps} steps"


def test_thesis_pixel_preset_learns_the_continuous_two_puck_stack() -> None:
    """The original's pixel rule (momentum SGD 1e-4 on the summed loss, He init, no clipping,
    tie-break, terminal time-outs), 112 px on the 0.448 m table, 2 pucks, seed 0: the last 50
    (epsilon-greedy, epsilon 1 -> 0.1 over 4000 steps) training episodes reach the goal in >= 80%
    within 5000 env steps; the run stops once they do (about 2000 steps here). The 3-seed
    curves are in benchmarks/results/dqn_learning.json."""
    env = gym.make("pucks/Stack-v0", num_pucks=2, resolution=112)
    config = DQNConfig.thesis_pixel(exploration_steps=4000, beta_anneal_steps=8000, device="cpu")
    stop = _StopAt80()
    result = train_dqn(env, config, seed=0, steps=5000, callback=stop)
    assert result.stopped_early and stop.reached(), f"{stop.last50()} after {result.env_steps} steps"


def test_lockstep_evaluation_plays_the_same_episodes_as_one_env_at_a_time() -> None:
    """Episodes in lockstep over 3 envs (one batched decision a step) give the same records, in
    seed order, as one env at a time, for a deterministic policy that reads the observation
    (varied lengths and outcomes, so an order mix-up would show)."""
    from agents.episodes import EpisodeLog, play_episode, play_episodes_lockstep

    def policy(obs: dict) -> int:  # pick the tallest cell; place on the other puck if its cell is even
        cells = obs["heightmap"].reshape(2, 28, 2, 28).max(axis=(1, 3)).ravel()
        order = np.argsort(-cells, kind="stable")
        return int(order[0] if not obs["holding"] or order[0] % 2 == 0 else order[1])

    seeds = [11, 12, 13, 14, 15, 16, 17]
    env = _grid_env()
    sequential = EpisodeLog([play_episode(env, policy, reset_seed=s) for s in seeds])
    lockstep = play_episodes_lockstep([_grid_env() for _ in range(3)], lambda obs: [policy(o) for o in obs], seeds)
    assert len({(r.length, r.success) for r in sequential.records}) > 1  # the episodes differ
    assert lockstep.records == sequential.records
