"""FC-DQN benchmark: env steps/s with learning on, gradient updates/s, replay memory.

Measures, side by side in one run:

* collection: env steps/s of ``train_dqn`` on ``pucks/Stack-v0`` (3 pucks, 112 px, kinematic
  executor) with a gradient update every step (batch 32), at epsilon ~1 (start of training:
  no forward pass to act) and at epsilon 0.1 (late training: a forward pass nearly every step),
  plus the same without learning;
* updates/s: ``DQNAgent.learn_step`` at batch 32 and 112 px, per torch thread count and on CUDA
  when available, plain and double DQN;
* replay memory per 100k transitions at 112 px: the buffer's allocated bytes, the resident
  memory it actually takes when filled with 20-step episodes, and the frames per transition of
  random-policy episodes of the real env.

Run: .venv/bin/python -m benchmarks.dqn [--quick] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import envs  # noqa: F401  (registers the gymnasium ids)
from agents.dqn import ActionSpec, DQNAgent, DQNConfig, train_dqn
from agents.replay import PrioritizedReplay

R = 112


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def collection_rate(steps: int, *, learn: bool, epsilon: float, threads: int) -> float:
    """Env steps/s of train_dqn on the 112 px 3-puck stack env."""
    torch.set_num_threads(threads)
    env = gym.make("pucks/Stack-v0", num_pucks=3, resolution=R)
    config = DQNConfig(
        learning_starts=32 if learn else 10**9, epsilon_start=epsilon, epsilon_end=epsilon,
        replay_capacity=max(1_000, steps), device="cpu",
    )
    train_dqn(env, config, seed=0, steps=40)  # warm-up (allocations, kernels)
    t = time.perf_counter()
    result = train_dqn(env, config, seed=0, steps=steps)
    return result.env_steps / (time.perf_counter() - t)


def update_rate(updates: int, *, device: str, threads: int, double_dqn: bool) -> float:
    """Gradient updates/s at batch 32 and 112 px on a buffer of real env transitions."""
    torch.set_num_threads(threads)
    agent = DQNAgent(ActionSpec(R, R * R, None), DQNConfig(device=device, double_dqn=double_dqn),
                     seed=0)
    env = gym.make("pucks/Stack-v0", num_pucks=3, resolution=R)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(256):
        action = int(rng.integers(R * R))
        nxt, reward, terminated, truncated, _ = env.step(action)
        agent.push(obs, action, reward, nxt, terminated, truncated)
        obs = env.reset()[0] if terminated or truncated else nxt
    for _ in range(3):
        agent.learn_step()
    if agent.device.type == "cuda":
        torch.cuda.synchronize()
    t = time.perf_counter()
    for _ in range(updates):
        agent.learn_step()
    if agent.device.type == "cuda":
        torch.cuda.synchronize()
    return updates / (time.perf_counter() - t)


def memory_report(fill: int, episode_length: int, random_steps: int) -> dict[str, Any]:
    """Bytes per 100k transitions at 112 px: allocated, measured resident, real-env frame ratio."""
    allocated = PrioritizedReplay(100_000, R).memory_bytes()
    rng = np.random.default_rng(0)
    before = _rss_bytes()
    buf = PrioritizedReplay(fill, R)
    frame = np.zeros((R, R), np.float32)
    for t in range(fill):
        nxt = frame.copy()
        nxt[rng.integers(R), rng.integers(R)] = 0.02  # every step changes the height map
        buf.push(frame, t % 2, int(rng.integers(R * R)), 0.0, nxt, (t + 1) % 2, False,
                 (t + 1) % episode_length == 0)
        frame = np.zeros((R, R), np.float32) if (t + 1) % episode_length == 0 else nxt
    resident = _rss_bytes() - before
    env = gym.make("pucks/Stack-v0", num_pucks=3, resolution=R)
    real = PrioritizedReplay(random_steps, R)
    obs, _ = env.reset(seed=0)
    for _ in range(random_steps):
        action = int(rng.integers(R * R))
        nxt, reward, terminated, truncated, _ = env.step(action)
        real.push(obs["heightmap"], obs["holding"], action, reward, nxt["heightmap"],
                  nxt["holding"], terminated, truncated)
        obs = env.reset()[0] if terminated or truncated else nxt
    return {
        "frame_bytes_112px": R * R,
        "allocated_bytes_per_100k": allocated,
        "resident_bytes_per_100k": resident * 100_000 / fill,
        "resident_frames_per_transition": buf._frame_count / fill,
        "random_policy_frames_per_transition": real._frame_count / random_steps,
        "naive_float32_obs_and_next_per_100k": 2 * 4 * R * R * 100_000,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    parser.add_argument("--json", help="also write the results to this JSON file")
    args = parser.parse_args()
    steps, updates, fill = (60, 10, 2_000) if args.quick else (400, 60, 20_000)
    rows: list[tuple[str, str, float]] = []
    cores = os.cpu_count() or 1
    thread_counts = sorted({1, min(2, cores)})
    for threads in thread_counts:
        rows.append((f"collect, learning on, eps 1.0, {threads} thr", "env steps/s",
                     collection_rate(steps, learn=True, epsilon=1.0, threads=threads)))
        rows.append((f"collect, learning on, eps 0.1, {threads} thr", "env steps/s",
                     collection_rate(steps, learn=True, epsilon=0.1, threads=threads)))
    rows.append(("collect, no learning, eps 0.1, 1 thr", "env steps/s",
                 collection_rate(steps, learn=False, epsilon=0.1, threads=1)))
    devices = [("cpu", t) for t in thread_counts]
    if torch.cuda.is_available():
        devices.append(("cuda", 1))
    for device, threads in devices:
        for double in (False, True):
            name = f"update b32 112px {device}{'' if device == 'cuda' else f' {threads} thr'}"
            rows.append((name + (" double" if double else ""), "updates/s",
                         update_rate(updates if device == "cpu" else 10 * updates, device=device,
                                     threads=threads, double_dqn=double)))
    mem = memory_report(fill, 20, 2_000 if not args.quick else 200)
    print(f"{'measurement':<44} {'unit':<12} {'value':>12}")
    for name, unit, value in rows:
        print(f"{name:<44} {unit:<12} {value:>12.1f}")
    for key, value in mem.items():
        unit = "bytes" if "bytes" in key or "per_100k" in key else "ratio"
        text = f"{value / 2**30:.3f} GiB" if value > 2**24 else f"{value:.3f}"
        print(f"{key:<44} {unit:<12} {text:>12}")
    if args.json:
        out = {"rows": [dataclasses.asdict(_Row(*r)) for r in rows], "memory": mem,
               "torch": torch.__version__, "cuda": torch.cuda.is_available(), "cores": cores}
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


@dataclasses.dataclass
class _Row:
    name: str
    unit: str
    value: float


if __name__ == "__main__":
    main()
