"""The optimiser builder: Adam's fused kernel is a switch that keeps Adam's rule and checkpoints."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from abstraction.compute import ComputeError
from abstraction.optim import make_optimizer
from agents.dqn import ActionSpec, DQNAgent, DQNConfig
from experiments.campaign.ledger import jsonable
from experiments.table_4_1 import TableConfig


def _params() -> list[torch.nn.Parameter]:
    torch.manual_seed(0)
    return [torch.nn.Parameter(torch.randn(s)) for s in ((64, 300), (64,), (16, 1, 3, 3))]


def _train(optimizer_of, steps: int = 40) -> list[torch.Tensor]:
    params = _params()
    opt = optimizer_of(params)
    gen = torch.Generator().manual_seed(1)
    for _ in range(steps):
        for p in params:
            p.grad = torch.randn(p.shape, generator=gen)
        opt.step()
    return [p.detach() for p in params]


def test_fused_adam_is_a_switch_that_keeps_adams_rule() -> None:
    assert not make_optimizer(_params(), "adam", 1e-3).defaults["fused"]
    assert make_optimizer(_params(), "adam", 1e-3, fused_adam=True).defaults["fused"]
    assert not make_optimizer(_params(), "sgd", 1e-3, fused_adam=True).defaults.get("fused")
    loop = _train(lambda ps: make_optimizer(ps, "adam", 1e-3, weight_decay=1e-4))
    fused = _train(lambda ps: make_optimizer(ps, "adam", 1e-3, weight_decay=1e-4, fused_adam=True))
    start = [p.detach() for p in _params()]
    for a, b, s in zip(loop, fused, start):
        assert not torch.equal(a, s)  # both moved
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    with pytest.raises(ComputeError, match="optimizer must be one of"):
        make_optimizer(_params(), "rmsprop", 1e-3, fused_adam=True)


def test_a_fused_adam_agent_resumes_a_loop_agents_checkpoint(tmp_path: Path) -> None:
    spec = ActionSpec(32, 4, 2)
    loop = DQNAgent(spec, DQNConfig.tiny(grid_network="branch", learning_starts=8), seed=0)
    heightmap = torch.zeros(32, 32, dtype=torch.uint8).numpy()
    obs = {"heightmap": heightmap, "holding": 0}
    for action in range(2 * loop.config.batch_size):
        loop.push(obs, action % spec.num_actions, float(action % 3 == 0), obs, False)
    for _ in range(3):
        assert loop.learn_step() is not None
    path = tmp_path / "loop.pt"
    loop.save_checkpoint(path)
    fused = DQNAgent(spec, DQNConfig.tiny(grid_network="branch", learning_starts=8, fused_adam=True), seed=1)
    fused.load_checkpoint(path)
    assert fused.optimizer.defaults["fused"]
    before = [p.detach().clone() for p in fused.online.parameters()]
    assert fused.learn_step() is not None
    assert any(not torch.equal(a, b) for a, b in zip(before, fused.online.parameters()))


def test_fused_adam_reaches_the_campaign_dqns_only_when_asked() -> None:
    default = TableConfig()
    assert "fused_adam" not in jsonable(default)  # earlier fingerprints unchanged
    assert not default.collect_config().dqn.fused_adam and not default.transfer_config().dqn.fused_adam
    figure = TableConfig.figure_4_2()
    assert figure.fused_adam
    assert figure.collect_config().dqn.fused_adam and figure.transfer_config().dqn.fused_adam
