"""What the FC-DQN's greedy actions do in its first steps on the 3-puck stack (issue 18, item 4).

The thesis's DQN from scratch is at 80% after 5335 +- 1540 steps, when epsilon is still about 0.5:
its greedy policy must be near perfect by step 4-5k (REPRODUCTION.md, "What the thesis's pace
requires"). Ours has found the goal 0-7 times by then. This probe trains ``DQNConfig.thesis_pixel``
with Table 4.1's schedule (epsilon 1 -> 0.1 over 10k steps, beta over 400k) and, before training
and every ``--every`` env steps, plays ``--episodes`` greedy episodes (epsilon 0, the original's
tie-break noise) from fixed starts, counting what the greedy actions do:

* ``pick_hit``: share of hand-empty greedy actions that take a puck (a uniformly random pixel: a
  few percent);
* ``place_on_puck``: share of holding greedy actions that stack the puck on another;
* ``two_stack`` / ``goal``: share of episodes in which a stack of 2 / the 3-stack was built.

Run: ``.venv/bin/python -m benchmarks.dqn_greedy_probe --steps 5000 --every 500 --out
benchmarks/results/dqn_greedy_probe.json`` (about 25 minutes on one core of a CPU without bf16 units).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from sim.atomic import atomic_write_bytes
from sim.state import NOT_HELD


def greedy_stats(agent: Any, env: Any, reset_seeds: list[int]) -> dict[str, float]:
    """What ``agent``'s greedy actions do in one episode from each of ``reset_seeds``."""
    picks = hits = places = stacked = two = goals = 0
    u = env.unwrapped
    for s in reset_seeds:
        obs, _ = env.reset(seed=s)
        done, tallest = False, 1
        while not done:
            held = u.state.held
            obs, _, terminated, truncated, info = env.step(agent.act(obs, epsilon=0.0))
            done = terminated or truncated
            if held == NOT_HELD:
                picks += 1
                hits += bool(info["action_succeeded"])
            else:
                places += 1
                stacked += bool(info["action_succeeded"]) and bool(u.state.levels[held] > 0)
            tallest = max(tallest, max(len(st) for st in u.state.stacks()) if u.state.stacks() else 1)
        two += tallest >= 2
        goals += bool(terminated)
    n = len(reset_seeds)
    return {"pick_hit": hits / max(picks, 1), "place_on_puck": stacked / max(places, 1), "picks": picks,
            "places": places, "two_stack": two / n, "goal": goals / n}


def run(steps: int, every: int, episodes: int, seed: int, resolution: int = 112,
        progress: Any = print) -> dict[str, Any]:
    """Train one DQN for ``steps`` env steps, probing its greedy actions every ``every`` steps."""
    import gymnasium as gym
    import torch

    import envs  # noqa: F401  (registers the gymnasium ids)
    from agents.dqn import DQNAgent, DQNConfig, train_dqn
    from sim.seeding import episode_seed, seed_everything

    torch.set_num_threads(1)
    seed_everything(seed)
    env = gym.make("pucks/Stack-v0", num_pucks=3, resolution=resolution)
    probe_env = gym.make("pucks/Stack-v0", num_pucks=3, resolution=resolution)
    config = DQNConfig.thesis_pixel(exploration_steps=10_000, beta_anneal_steps=400_000, device="cpu")
    agent = DQNAgent.for_env(env, config, seed=seed)
    starts = [episode_seed(seed + 10_000, i) for i in range(episodes)]  # not the training episodes
    probes: list[dict[str, Any]] = []
    t0 = time.perf_counter()

    def probe() -> None:
        stats = {"env_steps": agent.env_steps, "epsilon": agent.epsilon(),
                 "training_goals": int(sum(agent.history.successes)), **greedy_stats(agent, probe_env, starts)}
        probes.append(stats)
        progress(f"step {stats['env_steps']:5d} (epsilon {stats['epsilon']:.2f}, {stats['training_goals']} goals "
                 f"so far): greedy picks take a puck {stats['pick_hit']:.0%}, places stack {stats['place_on_puck']:.0%}, "
                 f"2-stack in {stats['two_stack']:.0%} and the goal in {stats['goal']:.0%} of {episodes} episodes")

    probe()

    def after_episode(_stats: Any) -> None:
        if agent.env_steps >= probes[-1]["env_steps"] + every:
            probe()

    train_dqn(env, config, seed=seed, steps=steps, agent=agent, callback=after_episode)
    if probes[-1]["env_steps"] != agent.env_steps:
        probe()
    env.close()
    probe_env.close()
    return {"seed": seed, "resolution": resolution, "steps": steps, "episodes_per_probe": episodes,
            "probes": probes, "training_successes": [bool(x) for x in agent.history.successes],
            "training_end_steps": list(agent.history.end_steps), "wall_s": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=5000, help="env steps of training (default 5000)")
    p.add_argument("--every", type=int, default=500, help="env steps between probes (default 500)")
    p.add_argument("--episodes", type=int, default=20, help="greedy episodes per probe (default 20)")
    p.add_argument("--resolution", type=int, default=112, help="image side in px (default 112)")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--out", type=Path, default=None, help="write the probes as JSON here")
    a = p.parse_args(argv)
    if a.steps < 1 or a.every < 1 or a.episodes < 1 or a.resolution < 8:
        p.error(f"need steps, every, episodes >= 1 and resolution >= 8; got steps={a.steps}, every={a.every}, "
                f"episodes={a.episodes}, resolution={a.resolution}")
    out = run(a.steps, a.every, a.episodes, a.seed, a.resolution)
    if a.out is not None:
        atomic_write_bytes(a.out, json.dumps({"command": vars(a) | {"out": str(a.out)}, **out}, indent=1).encode())
        print(f"wrote {a.out}")
    return out


if __name__ == "__main__":
    main()
