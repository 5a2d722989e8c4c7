"""Grid-world DQN networks side by side: the FC-DQN trunk against the original's branch network.

Figure 4.2's cost is its DQNs' (four methods x 5,000 steps x 20 runs x 2 panels), and the grid
world is seen at 112 px (28 px a cell), so each update costs what the pixel world's does with the
FC-DQN trunk. The original grid DQN (``grid_network='branch'``, :class:`agents.dqn.BranchQNetwork`)
is a far smaller network. Measured in one run, alternating the two so that a load on the machine
falls on both alike, on the 4 x 4 grid 3-puck stack with the thesis's grid learning rule
(:meth:`DQNConfig.thesis_grid`):

* FLOPs of one forward pass (``torch.utils.flop_counter``) and parameters;
* gradient updates/s (batch 32) on a buffer of real env transitions;
* env steps/s of ``train_dqn`` with an update every step.

Run: .venv/bin/python -m benchmarks.grid_network [--updates 200] [--steps 300] [--repeats 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

import envs  # noqa: F401  (registers the gymnasium ids)
from agents.dqn import ActionSpec, DQNAgent, DQNConfig, train_dqn
from experiments.results import write_json

NETWORKS = ("trunk", "branch")
ENV_KWARGS = {"num_pucks": 3, "grid_size": 4}


def _config(network: str) -> DQNConfig:
    return DQNConfig.thesis_grid(grid_network=network, device="cpu", learning_starts=32)


def _filled_agent(network: str) -> DQNAgent:
    env = gym.make("pucks/GridStack-v0", **ENV_KWARGS)
    agent = DQNAgent(ActionSpec.from_env(env), _config(network), seed=0)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(256):
        action = int(rng.integers(agent.spec.num_actions))
        nxt, reward, terminated, truncated, _ = env.step(action)
        agent.push(obs, action, reward, nxt, terminated, truncated)
        obs = env.reset()[0] if terminated or truncated else nxt
    return agent


def forward_flops(agent: DQNAgent) -> int:
    r = agent.spec.resolution
    hm = torch.zeros(1, r, r, dtype=torch.uint8)
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        agent.online(hm, torch.zeros(1, dtype=torch.long))
    return int(counter.get_total_flops())


def update_rate(agent: DQNAgent, updates: int) -> float:
    for _ in range(3):
        agent.learn_step()
    t = time.perf_counter()
    for _ in range(updates):
        agent.learn_step()
    return updates / (time.perf_counter() - t)


def collection_rate(network: str, steps: int) -> float:
    env = gym.make("pucks/GridStack-v0", **ENV_KWARGS)
    t = time.perf_counter()
    result = train_dqn(env, _config(network), seed=0, steps=steps)
    return result.env_steps / (time.perf_counter() - t)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=200, help="timed updates per repeat")
    parser.add_argument("--steps", type=int, default=300, help="env steps per collection repeat")
    parser.add_argument("--repeats", type=int, default=3, help="alternating repeats (the median is reported)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--json", default=None, help="write the figures here")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    agents = {n: _filled_agent(n) for n in NETWORKS}
    rows: dict[str, dict[str, Any]] = {
        n: {"forward_mflop": forward_flops(a) / 1e6, "parameters": sum(p.numel() for p in a.online.parameters()),
            "updates_per_s": [], "env_steps_per_s": []} for n, a in agents.items()}
    for _ in range(args.repeats):
        for n in NETWORKS:
            rows[n]["updates_per_s"].append(update_rate(agents[n], args.updates))
            rows[n]["env_steps_per_s"].append(collection_rate(n, args.steps))
    for row in rows.values():
        for key in ("updates_per_s", "env_steps_per_s"):
            row[key] = float(np.median(row[key]))
    ratios = {key: rows["branch"][key] / rows["trunk"][key] for key in ("updates_per_s", "env_steps_per_s")}
    out = {"what": "grid DQN networks, 4 x 4 grid 3-puck stack, 112 px, thesis_grid rule, batch 32",
           "threads": args.threads, "repeats": args.repeats, "rows": rows, "branch_over_trunk": ratios,
           "precision": agents["trunk"].precision}
    print(f"{'network':8} {'MFLOP/fwd':>10} {'params':>10} {'updates/s':>10} {'env steps/s':>12}")
    for n, row in rows.items():
        print(f"{n:8} {row['forward_mflop']:10.1f} {row['parameters']:10d} {row['updates_per_s']:10.1f} "
              f"{row['env_steps_per_s']:12.1f}")
    print(f"branch / trunk: updates {ratios['updates_per_s']:.2f}x, env steps {ratios['env_steps_per_s']:.2f}x")
    if args.json:
        write_json(args.json, out)
    return out


if __name__ == "__main__":
    main()
