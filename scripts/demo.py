"""The demo: experience -> OPI -> quotient MDP -> a policy that stacks pucks, kinematic and UR5.

    python -m scripts.demo                    # pixel actions, about 2 minutes on 2 CPU cores
    python -m scripts.demo --grid             # the 3 x 3 grid world, about 25 s
    python -m scripts.demo --tiny --out /tmp/d   # seconds, grid world, kinematic only (tests)

Task (default): the 2-puck stack with **pixel actions** (``pucks/Stack-v0``) on the 0.448 m
table at 48 x 48 px (2,304 pick / place actions a state, 9.3 mm a pixel; the thesis uses 112 px,
which does not fit the demo's time budget). Experience: 1000 steps of an FC-DQN with the
original's pixel learning rule (``DQNConfig.thesis_pixel``), half of the episodes played by the
scripted solver so that goal transitions are frequent; all steps enter the DQN's replay and are
the dataset. OPI with the DRN classifier (thesis schedule in shape: momentum SGD, lr 0.1 divided
by 10 at one and two thirds of 200 steps) partitions them; the quotient MDP is printed and its
policy is evaluated for 50 episodes in the kinematic world, then executed with the simulated UR5
(``executor="arm"``, same task and resolution) for a few episodes. ``--grid`` runs the 3 x 3 grid
world instead (84 px, 9 actions, the grid CNN, 3000 DQN steps with 20% scripted episodes).

Writes ``OUT/`` (default ``runs/demo``): ``summary.json``, ``partition.png`` (example states
with the predicted block of every action), ``collect.png`` (the collection's learning curve),
``demo.rrd`` (rerun: height map, quotient Q-map, predicted block of every action as a
segmentation image, and chosen action, for 5 kinematic episodes and every UR5 step) and
``arm.rrd`` (the UR5's links, suction and pucks during its episodes). Everything is written
into a temporary folder next to ``OUT`` which replaces ``OUT`` only at the end, so Ctrl-C
never leaves half-written files.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.quotient_agent import evaluate_quotient_agent
from envs.task_table import TaskSpec
from experiments.pipeline import (
    CollectConfig,
    PartitionConfig,
    PipelineError,
    collect,
    format_quotient,
    partition,
)
from experiments.results import plot_curve, save_figure, write_json
from scripts._cli import add_precision, cli_errors, progress_bar, set_threads
from sim.heights import to_metres


@dataclass
class DemoConfig:
    """Embedded defaults of the demo."""

    task: TaskSpec = field(default_factory=lambda: TaskSpec("stack", num_pucks=2, resolution=48))
    """The stacking task (kinematic and arm); pixel actions by default."""
    collect: CollectConfig = field(default_factory=lambda: _pixel_collect(1000))
    """Experience collection."""
    partition: PartitionConfig = field(default_factory=lambda: _pixel_partition())
    """OPI and the kinematic evaluation (50 episodes)."""
    arm_episodes: int = 5
    """Episodes executed with the UR5 (0: skip the arm)."""

    @classmethod
    def grid(cls) -> "DemoConfig":
        """The 3 x 3 grid world (9 actions), the grid CNN."""
        return cls(task=TaskSpec("grid-stack", num_pucks=2, grid_size=3), collect=_default_collect(3000),
                   partition=PartitionConfig())

    @classmethod
    def tiny(cls) -> "DemoConfig":
        """Seconds-long settings for tests (the 3 x 3 grid world, kinematic only)."""
        return cls(task=TaskSpec("grid-stack", num_pucks=2, grid_size=3), collect=CollectConfig.tiny(),
                   partition=PartitionConfig.tiny(), arm_episodes=0)


def _pixel_collect(steps: int) -> CollectConfig:

    return CollectConfig.thesis(False, steps, scripted_fraction=0.5, exploration_steps=steps,
                                replay_capacity=steps, device="cpu")


def _pixel_partition() -> PartitionConfig:
    from abstraction.classifiers.training import TrainConfig
    from abstraction.opi import OPIConfig

    train = TrainConfig.thesis_drn(200, eval_every=40)
    return PartitionConfig(opi=OPIConfig(max_blocks=10, size_threshold=10, max_iterations=6), train=train)


def _default_collect(steps: int) -> CollectConfig:
    from agents.dqn import DQNConfig

    # the original's grid learning rule; an update every 8 steps keeps the demo short
    dqn = DQNConfig.thesis_grid(train_frequency=8, exploration_steps=steps, replay_capacity=steps,
                                device="cpu")
    return CollectConfig(steps=steps, num_transitions=steps, scripted_fraction=0.2, dqn=dqn)


def plot_partition(path: Path, result: Any, data: Any, agent: Any, max_states: int = 6) -> Path:
    """Example next states of each abstract state with every action coloured by its predicted block."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.rerun_log import action_image

    blocks = result.next_state_blocks
    live = [m for m in range(result.num_state_blocks) if not result.terminal[m] and np.any(blocks == m)]
    shown = live[:max_states] or [0]
    fig, axes = plt.subplots(2, len(shown), figsize=(2.6 * len(shown), 5.4), squeeze=False)
    cmap = plt.get_cmap("tab10", max(result.num_sa_blocks, 1))
    for j, m in enumerate(shown):
        idx = np.flatnonzero(blocks == m)
        i = int(idx[0]) if idx.size else 0
        state = {k: v[i:i + 1] for k, v in data.next_states.items()}
        hm = to_metres(state["heightmap"][0])
        pred = agent.classifier.predict_proba(state)[0].argmax(axis=-1)
        seg = action_image(pred, hm.shape[0])
        axes[0, j].imshow(hm, cmap="viridis")
        axes[0, j].set_title(f"state {m} ({idx.size})\nholding={int(state['holding'][0])}", fontsize=8)
        im = axes[1, j].imshow(seg, cmap=cmap, vmin=-0.5, vmax=result.num_sa_blocks - 0.5)
        axes[1, j].set_title("block of each action", fontsize=8)
        for ax in axes[:, j]:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.colorbar(im, ax=axes[1, :].tolist(), ticks=range(result.num_sa_blocks), label="block id",
                 shrink=0.8)
    fig.suptitle(f"OPI partition: {result.num_state_blocks} abstract states, "
                 f"{result.num_sa_blocks} state-action blocks", fontsize=9)
    return save_figure(fig, path)


def run_demo(config: DemoConfig, *, seed: int, out: Path, rerun: bool = True,
             progress: bool = True) -> dict[str, Any]:
    """Run the demo into a temporary folder and move it to ``out``; returns the summary."""
    from experiments.rerun_log import StepRecorder

    start = time.perf_counter()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.tmp-"))
    os.chmod(tmp, 0o755)  # mkdtemp makes 0700 folders
    recorder: StepRecorder | None = None
    try:
        env = config.task.make("kinematic")
        u = env.unwrapped
        where = f"{u.grid_size}x{u.grid_size} grid" if u.grid_size is not None else \
            f"{u.workspace.resolution} px pixel actions on the {u.workspace.size:.3f} m table"
        meta_line = f"task {u.task.name}, {u.num_pucks} pucks, {where}"
        print(f"[demo] {meta_line}; collecting {config.collect.steps} steps "
              f"(DQN, {config.collect.scripted_fraction:.0%} scripted episodes)", flush=True)
        with progress_bar(config.collect.steps, "collect", progress) as bar:
            col = collect(env, config.collect, seed=seed, progress=bar.update)
        t_collect = time.perf_counter() - start
        data = col.transitions
        print(f"[demo] {len(data)} transitions, {int(data.dones.sum())} reach the goal; "
              f"running OPI", flush=True)
        plot_curve(tmp / "collect.png", {"episode return": (col.summary["curve"]["end_steps"],
                                                            col.summary["curve"]["returns"])},
                   "env steps", "return (goal = 10)", "experience collection (DQN + scripted)")

        if rerun:
            recorder = StepRecorder(tmp / "demo.rrd", application_id="pucks_demo")
        t0 = time.perf_counter()
        with progress_bar(config.partition.eval_episodes, "evaluate (kinematic)", progress) as bar:
            part = partition(data, env, config.partition, seed=seed,
                             progress=lambda: bar.update(1))
        t_partition = time.perf_counter() - t0
        steps_logged = [0]

        def hook_for(prefix: str) -> Any:
            def hook(step: int, obs: dict, action: int, proba: np.ndarray, q_map: np.ndarray) -> None:
                if recorder is not None:
                    recorder.log(steps_logged[0], obs["heightmap"], action, q_values=q_map,
                                 blocks=proba.argmax(axis=-1), prefix=prefix)
                steps_logged[0] += 1
            return hook

        print(format_quotient(part.summary["quotient"]))
        kin = part.evaluation
        print(f"[demo] quotient policy, kinematic world: success {kin.success_rate:.0%} over "
              f"{kin.episodes} episodes, mean reward {kin.mean_reward:.2f}", flush=True)
        # record a few kinematic episodes (the evaluation above is not slowed by logging)
        if recorder is not None:
            evaluate_quotient_agent(part.agent, env, episodes=min(5, config.partition.eval_episodes),
                                    seed=seed + 1, hook=hook_for("kinematic"))
        env.close()
        plot_partition(tmp / "partition.png", part.opi, data, part.agent)

        arm: dict[str, Any] | None = None
        t_arm = 0.0
        if config.arm_episodes > 0:
            t0 = time.perf_counter()
            arm_recorder = None
            options: dict[str, Any] = {}
            if rerun:  # the arm's links, suction and pucks on the physics timeline
                from skills.recording import RerunRecorder

                arm_recorder = RerunRecorder(tmp / "arm.rrd", application_id="pucks_demo_arm")
                options = {"observers": [arm_recorder], "observe_every": 25}
            arm_env = config.task.make("arm", executor_options=options)
            try:
                with progress_bar(config.arm_episodes, "UR5 episodes", progress) as bar:
                    ev = evaluate_quotient_agent(part.agent, arm_env, episodes=config.arm_episodes,
                                                 seed=seed, hook=hook_for("arm"),
                                                 progress=lambda: bar.update(1))
            finally:
                arm_env.close()
                if arm_recorder is not None:
                    arm_recorder.close()
                    arm_recorder.stream.disconnect()
            t_arm = time.perf_counter() - t0
            arm = ev.evaluation_summary()
            print(f"[demo] quotient policy, UR5 (arm executor): success {ev.success_rate:.0%} over "
                  f"{ev.episodes} episodes, mean reward {ev.mean_reward:.2f}", flush=True)
        if recorder is not None:
            recorder.close()
            recorder = None
        summary = {
            "seed": seed,
            "task": config.task.to_dict(),
            "metadata": dict(data.metadata),
            "collect": {k: v for k, v in col.summary.items() if k != "curve"},
            "quotient": part.summary["quotient"],
            "kinematic": kin.evaluation_summary(),
            "arm": arm,
            "wall_time_s": {"collect": t_collect, "partition_and_eval": t_partition, "arm": t_arm,
                            "total": time.perf_counter() - start},
            "files": sorted(p.name for p in tmp.iterdir()) + ["summary.json"],
        }
        write_json(tmp / "summary.json", summary)
        _replace_dir(tmp, out)
        print(f"[demo] wrote {out}/ ({', '.join(summary['files'])}) in "
              f"{summary['wall_time_s']['total']:.0f} s", flush=True)
        return summary
    except BaseException:
        if recorder is not None:
            recorder.close()
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _replace_dir(src: Path, dst: Path) -> None:
    """Move the finished folder ``src`` to ``dst``, replacing an old ``dst`` as a whole."""
    old = None
    if dst.exists():
        old = Path(tempfile.mkdtemp(dir=dst.parent, prefix=f".{dst.name}.old-"))
        os.rmdir(old)
        os.rename(dst, old)
    os.rename(src, dst)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m scripts.demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--out", type=Path, default=Path("runs/demo"), help="output folder (default runs/demo)")
    p.add_argument("--tiny", action="store_true", help="seconds-long configuration (kinematic only)")
    p.add_argument("--grid", action="store_true", help="the 3 x 3 grid world instead of pixel actions")
    p.add_argument("--steps", type=int, default=None, help="collection steps (default 1000; --grid 3000)")
    p.add_argument("--arm-episodes", type=int, default=None, help="UR5 episodes (default 5)")
    p.add_argument("--no-rerun", action="store_true", help="skip the .rrd recording")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    add_precision(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    with cli_errors():
        set_threads(args.threads)
        config = DemoConfig.tiny() if args.tiny else DemoConfig.grid() if args.grid else DemoConfig()
        if args.steps is not None:
            if args.steps < 1:
                raise PipelineError(f"--steps must be >= 1, got {args.steps}")
            grid = config.task.is_grid
            config = dataclasses.replace(config, collect=_default_collect(args.steps) if grid else _pixel_collect(args.steps))
        if args.arm_episodes is not None:
            if args.arm_episodes < 0:
                raise PipelineError(f"--arm-episodes must be >= 0, got {args.arm_episodes}")
            config = dataclasses.replace(config, arm_episodes=args.arm_episodes)
        config = dataclasses.replace(
            config, collect=dataclasses.replace(config.collect, dqn=dataclasses.replace(config.collect.dqn, precision=args.precision)),
            partition=dataclasses.replace(config.partition, precision=args.precision))
        run_demo(config, seed=args.seed, out=args.out, rerun=not args.no_rerun,
                 progress=not args.no_progress)
        return 0
    return 1


if __name__ == "__main__":
    sys.exit(main())
