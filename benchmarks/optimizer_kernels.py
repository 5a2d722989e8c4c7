"""Optimiser kernels side by side: torch's per-tensor loop against its fused kernel, on the DQNs.

The campaigns' time is DQN updates. Each update ends in an optimiser step over every weight, and
torch's default CPU implementation walks each tensor once per operation (Adam: about eight
passes); torch's fused kernels make one. ``abstraction.optim`` offers Adam's as the
``fused_adam`` switch (not bit-identical to the loop, so off by default) and keeps SGD on the
loop: its fused kernel gives the loop's bits but is not faster here. Measured in one run,
alternating loop and fused, in core-seconds (``time.process_time``, so the other jobs of a busy
machine weigh less than on a wall clock):

* the pixel FC-DQN (:meth:`DQNConfig.thesis_pixel`: momentum SGD) on the 3-puck stack at 112 px;
* the grid branch DQN (:meth:`DQNConfig.thesis_grid`: Adam) on the 4 x 4 grid 3-puck stack;

per row: core-milliseconds of one optimiser step, gradient updates per core-second (batch 32, on a buffer of real
env transitions), env steps per core-second of ``train_dqn`` with an update every step (grid only: Figure
4.2's cost), and whether the two kernels' weights are bit-identical after the same updates.

Run: .venv/bin/python -m benchmarks.optimizer_kernels [--updates 30] [--steps 200] [--repeats 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import envs  # noqa: F401  (registers the gymnasium ids)
from agents.dqn import ActionSpec, DQNAgent, DQNConfig, train_dqn
from experiments.results import write_json

CASES = {
    "pixel_sgd": ("pucks/Stack-v0", {"num_pucks": 3}, DQNConfig.thesis_pixel),
    "grid_adam": ("pucks/GridStack-v0", {"num_pucks": 3, "grid_size": 4},
                  lambda **kw: DQNConfig.thesis_grid(grid_network="branch", **kw)),
}
KERNELS = ("loop", "fused")


def _config(case: str, kernel: str) -> DQNConfig:
    config = CASES[case][2](device="cpu", learning_starts=32)
    return dataclasses.replace(config, fused_adam=kernel == "fused" and config.optimizer == "adam")


def _with_fused_sgd(agent: DQNAgent) -> DQNAgent:
    """``agent`` with its SGD rebuilt on torch's fused kernel (abstraction.optim does not use it)."""
    c = agent.config
    agent.optimizer = torch.optim.SGD(agent.online.parameters(), lr=c.learning_rate, momentum=c.momentum,
                                      weight_decay=c.weight_decay, fused=True)
    return agent


def filled_agent(case: str, kernel: str, transitions: int = 128) -> DQNAgent:
    env_id, kwargs, _ = CASES[case]
    env = gym.make(env_id, **kwargs)
    agent = DQNAgent(ActionSpec.from_env(env), _config(case, kernel), seed=0)
    if kernel == "fused" and agent.config.optimizer == "sgd":
        _with_fused_sgd(agent)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(transitions):
        action = int(rng.integers(agent.spec.num_actions))
        nxt, reward, terminated, truncated, _ = env.step(action)
        agent.push(obs, action, reward, nxt, terminated, truncated)
        obs = env.reset()[0] if terminated or truncated else nxt
    return agent


def step_ms(agent: DQNAgent, repeats: int = 20) -> float:
    """Core-milliseconds of one optimiser step on the agent's gradients (weights restored after)."""
    agent.learn_step()  # leaves gradients in place
    saved = copy.deepcopy((agent.online.state_dict(), agent.optimizer.state_dict()))
    t = time.process_time()
    for _ in range(repeats):
        agent.optimizer.step()
    elapsed = (time.process_time() - t) / repeats
    agent.online.load_state_dict(saved[0])
    agent.optimizer.load_state_dict(saved[1])
    return 1e3 * elapsed


def update_rate(agent: DQNAgent, updates: int) -> float:
    for _ in range(3):
        agent.learn_step()
    t = time.process_time()
    for _ in range(updates):
        agent.learn_step()
    return updates / (time.process_time() - t)


def collection_rate(case: str, kernel: str, steps: int) -> float:
    env_id, kwargs, _ = CASES[case]
    config = _config(case, kernel)  # train_dqn builds its agent: Adam's loop unless fused_adam
    env = gym.make(env_id, **kwargs)
    t = time.process_time()
    result = train_dqn(env, config, seed=0, steps=steps)
    return result.env_steps / (time.process_time() - t)


def bit_identical(case: str, updates: int = 10) -> bool:
    """Whether loop and fused give the same weights after the same ``updates`` from one seed."""
    agents = [filled_agent(case, k) for k in KERNELS]
    for _ in range(updates):
        for a in agents:
            a.learn_step()
    return all(torch.equal(p, q) for p, q in zip(agents[0].online.parameters(), agents[1].online.parameters()))


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=30, help="timed updates per repeat")
    parser.add_argument("--steps", type=int, default=200, help="env steps per grid train_dqn repeat")
    parser.add_argument("--repeats", type=int, default=3, help="alternating repeats (the median is reported)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--json", default=None, help="write the figures here")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    agents = {(c, k): filled_agent(c, k) for c in CASES for k in KERNELS}
    raw: dict[tuple[str, str], dict[str, list[float]]] = {key: {} for key in agents}
    for _ in range(args.repeats):
        for case in CASES:
            for kernel in KERNELS:
                figures = raw[(case, kernel)]
                agent = agents[(case, kernel)]
                figures.setdefault("optimizer_step_ms", []).append(step_ms(agent))
                figures.setdefault("updates_per_s", []).append(update_rate(agent, args.updates))
                if case.startswith("grid"):
                    figures.setdefault("env_steps_per_s", []).append(collection_rate(case, kernel, args.steps))
    rows: dict[str, Any] = {}
    for case in CASES:
        row: dict[str, Any] = {"optimizer": agents[(case, "loop")].config.optimizer,
                               "parameters": sum(p.numel() for p in agents[(case, "loop")].online.parameters()),
                               "bit_identical": bit_identical(case)}
        for kernel in KERNELS:
            row[kernel] = {k: float(np.median(v)) for k, v in raw[(case, kernel)].items()}
        row["fused_over_loop"] = {k: (row["loop"][k] / row["fused"][k] if k == "optimizer_step_ms"
                                      else row["fused"][k] / row["loop"][k]) for k in row["loop"]}
        rows[case] = row
    out = {"what": "optimiser kernels (torch loop vs fused), batch 32, DQN presets of the thesis",
           "threads": args.threads, "repeats": args.repeats, "updates": args.updates,
           "precision": agents[("pixel_sgd", "loop")].precision, "rows": rows}
    for case, row in rows.items():
        ratio = row["fused_over_loop"]
        print(f"{case} ({row['optimizer']}, {row['parameters']:,} weights; bit-identical: {row['bit_identical']})")
        for kernel in KERNELS:
            figs = ", ".join(f"{k} {v:.2f}" for k, v in row[kernel].items())
            print(f"  {kernel:5} {figs}")
        print("  fused / loop: " + ", ".join(f"{k} {v:.2f}x" for k, v in ratio.items()))
    if args.json:
        write_json(args.json, out)
    return out


if __name__ == "__main__":
    main()
