"""Play puck-world episodes and write a rerun recording (.rrd), headless.

Logged on the ``step`` timeline: the height map (depth image, metres), the chosen pixel, the
reward, whether the action succeeded, and the puck poses in 3D (boxes, world frame). With
``--executor arm`` the UR5 is logged too: link poses, joint angles, TCP target and suction on
a ``physics`` timeline as well.

    python -m scripts.record --env pucks/Stack-v0 --policy scripted --episodes 3 --out runs/stack.rrd
    python -m scripts.record --executor arm --episodes 1 --out runs/arm.rrd
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import rerun as rr

import envs  # noqa: F401  (registers the gymnasium ids)
from agents.scripted import scripted_action
from envs.task_table import PUCK_IDS
from sim.atomic import atomic_path
from sim.seeding import make_rng
from sim.workspace import PUCK_HEIGHT


def log_step(stream: rr.RecordingStream, step: int, env, obs, action: int | None, reward: float,
             succeeded: bool, episode: int) -> None:
    """Log one env step (``action`` None at reset) on the ``step`` timeline."""
    inner = env.unwrapped
    stream.set_time("step", sequence=step)
    stream.log("camera/heightmap", rr.DepthImage(np.asarray(obs["heightmap"], np.float32), meter=1.0))
    if action is not None:
        if inner.grid_size is None:
            row, col = inner.workspace.action_to_pixel(action)
        else:
            row, col = inner.workspace.world_to_pixel(*inner.action_to_world(action))
        stream.log("camera/heightmap/action", rr.Points2D([[col + 0.5, row + 0.5]], radii=1.5, colors=[[255, 40, 40]]))
        stream.log("reward", rr.Scalars([reward]))
        stream.log("action_succeeded", rr.Scalars([float(succeeded)]))
    stream.log("episode", rr.Scalars([float(episode)]))
    stream.log("holding", rr.Scalars([float(obs["holding"])]))
    state = inner.state
    poses = state.poses()
    present = ~np.isnan(poses[:, 0])
    half = np.column_stack([state.radii, state.radii, np.full(state.num_pucks, PUCK_HEIGHT / 2)])
    stream.log("world/puck_state", rr.Boxes3D(centers=poses[present], half_sizes=half[present]))


def record(env_id: str, policy: str, episodes: int, out: Path, seed: int, executor: str,
           **env_kwargs) -> dict[str, float]:
    """Play ``episodes`` and write ``out`` atomically; returns the success rate and steps."""
    env = gym.make(env_id, executor=executor, **env_kwargs)
    rng = make_rng(seed)
    env.action_space.seed(seed)
    successes, step = 0, 0
    try:
        with atomic_path(out) as tmp:
            recorder = None
            if executor == "arm":
                from skills.recording import RerunRecorder

                recorder = RerunRecorder(tmp)
                env.unwrapped.executor.arm.observers.append(recorder)
                stream = recorder.stream
            else:
                stream = rr.RecordingStream("pucks_record")
                stream.save(str(tmp))
            for episode in range(episodes):
                obs, _ = env.reset(seed=seed + episode)
                log_step(stream, step, env, obs, None, 0.0, False, episode)
                while True:
                    action = scripted_action(env, rng) if policy == "scripted" else int(env.action_space.sample())
                    step += 1
                    if recorder is not None:
                        recorder.step_index = step
                    obs, reward, term, trunc, info = env.step(action)
                    log_step(stream, step, env, obs, action, reward, info["action_succeeded"], episode)
                    if term or trunc:
                        successes += int(term)
                        break
            stream.flush()
    finally:
        env.close()
    return {"success_rate": successes / episodes, "steps": step}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="pucks/Stack-v0", help="gymnasium id")
    parser.add_argument("--policy", choices=["scripted", "random"], default="scripted")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--executor", choices=["kinematic", "arm"], default="kinematic")
    parser.add_argument("--num-pucks", type=int, default=None)
    parser.add_argument("--out", type=Path, default=Path("runs/record.rrd"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.env not in gym.registry or not args.env.startswith("pucks/"):
        parser.error(f"unknown puck-world env {args.env!r}; choose one of {sorted(PUCK_IDS)}")
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    kwargs = {} if args.num_pucks is None else {"num_pucks": args.num_pucks}
    result = record(args.env, args.policy, args.episodes, args.out, args.seed, args.executor, **kwargs)
    print(f"{args.env} ({args.executor}, {args.policy}): success {result['success_rate']:.0%} "
          f"over {args.episodes} episodes, {result['steps']} steps -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
