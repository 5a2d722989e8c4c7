"""The original aamas_19 FC-DQN (its TF1 code, unmodified) on its own ``ContinuousPuckStack``,
run under TensorFlow 2.15's ``compat.v1``: a measuring instrument for the DQN column of Table
4.1, not part of the project (set up with ``setup.sh`` beside this file; see README.md).

The settings are those of the original README's pixel DQN (``dqn_fc 4 112 3 --max-time-steps
400000 --exploration-fraction 0.025 --learning-rate 0.0001 --num-filters 32 64 64 32
--filter-sizes 8 8 3 1 --strides 4 2 1 1 --upsample upsample_after``; replay 20k, its script's
default): epsilon 1 -> 0.1 over 10k steps, beta 0.4 -> 1 over 400k. Only two things are shimmed:
``tf.contrib.layers``' initialisers (TF2 has them under ``tf.initializers``) and ``gym`` (now
gymnasium; only ``spaces`` is used). The run stops at the first 50-episode window of >= 80%
goals or at ``--max-steps`` env steps and writes the per-episode record as JSON.
"""
import argparse
import json
import os
import random
import sys
import time
import types

import numpy as np
import tensorflow.compat.v1 as tf

tf.disable_v2_behavior()
tf.logging.set_verbosity(tf.logging.ERROR)


def _vs(factor=2.0, mode="FAN_IN", uniform=False):
    return tf.initializers.variance_scaling(scale=factor, mode=mode.lower(),
                                            distribution="uniform" if uniform else "truncated_normal")


tf.contrib = types.SimpleNamespace(layers=types.SimpleNamespace(
    variance_scaling_initializer=_vs, l2_regularizer=lambda w: tf.keras.regularizers.l2(w)))
sys.modules["tensorflow"] = tf
import gymnasium  # noqa: E402

sys.modules["gym"] = gymnasium

from abstract import constants  # noqa: E402
from abstract.agents.dqn_fc import DQNFC  # noqa: E402
from abstract.agents.solver import Solver  # noqa: E402
from abstract.envs.continuous_puck_stack import ContinuousPuckStack  # noqa: E402
from benchmarks.dqn_learning import first_window_at  # noqa: E402  (the project's 80%-window rule)


class Stop(Exception):
    pass


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--num-blocks", type=int, default=4)
    p.add_argument("--num-pucks", type=int, default=3)
    p.add_argument("--max-steps", type=int, default=15000)
    p.add_argument("--schedule-steps", type=int, default=400000, help="--max-time-steps of the original")
    p.add_argument("--exploration-fraction", type=float, default=0.025)
    p.add_argument("--buffer-size", type=int, default=20000)
    p.add_argument("--out", required=True)
    a = p.parse_args()
    random.seed(a.seed)
    np.random.seed(a.seed)
    tf.set_random_seed(a.seed)

    env = ContinuousPuckStack(a.num_blocks, a.num_pucks, a.num_pucks, 112)
    successes, end_steps, t0 = [], [], time.time()
    step_count = [0]
    inner_step = env.step

    def step(action):
        state, reward, done, info = inner_step(action)
        step_count[0] += 1
        if done:
            successes.append(bool(reward > 0))
            end_steps.append(step_count[0])
            window = successes[-50:]
            if len(successes) % 50 == 0:
                print(f"steps {step_count[0]} episodes {len(successes)} goals {sum(successes)} "
                      f"last50 {np.mean(window):.2f} {time.time() - t0:.0f}s", flush=True)
            if len(successes) >= 50 and np.mean(window) >= 0.8:
                raise Stop
        if step_count[0] >= a.max_steps:
            raise Stop
        return state, reward, done, info

    env.step = step
    side = a.num_blocks * 28
    agent = DQNFC(env, (side, side, 1), (112, 112), [32, 64, 64, 32], [8, 8, 3, 1], [4, 2, 1, 1], 1e-4, 32,
                  constants.OPT_MOMENTUM, a.exploration_fraction, 1.0, 0.1, a.schedule_steps,
                  buffer_size=a.buffer_size, prioritized_replay=True, target_net=True, target_update_freq=100,
                  upsample_after=True)
    agent.start_session(1, None)
    solver = Solver(env, agent, a.schedule_steps, learning_start=60, train_freq=1, max_episodes=15000,
                    print_freq=None)
    try:
        solver.run()
    except Stop:
        pass
    first_80 = first_window_at(successes, end_steps)
    partial = f"{a.out}.partial"
    with open(partial, "w") as f:
        json.dump({"seed": a.seed, "num_blocks": a.num_blocks, "num_pucks": a.num_pucks,
                   "schedule_steps": a.schedule_steps, "exploration_fraction": a.exploration_fraction,
                   "buffer_size": a.buffer_size, "env_steps": step_count[0], "first_80": first_80,
                   "goals": int(sum(successes)), "episodes": len(successes), "successes": successes,
                   "end_steps": end_steps, "wall_s": time.time() - t0}, f)
    os.replace(partial, a.out)
    print("first_80", first_80, "goals", sum(successes), "episodes", len(successes))


if __name__ == "__main__":
    main()
