"""collect / partition / transfer command lines on their tiny configurations, and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.dqn import DQNAgent, DQNConfig
from envs.task_table import TaskSpec, UnknownTaskError
from scripts import collect, partition, transfer

TASK = ["--task", "grid-stack", "--num-pucks", "2", "--grid-size", "3"]


@pytest.fixture(scope="module")
def collected(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("collect")
    assert collect.main([*TASK, "--tiny", "--seed", "3", "--out", str(out), "--no-progress",
                         "--rerun", str(out / "c.rrd")]) == 0
    return out


def run_error(capsys, main, argv: list[str]) -> str:
    """Run a CLI expected to fail; return its one-line stderr message."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1, err
    return lines[0]


def test_collect_writes_dataset_checkpoint_json_and_plot(collected: Path) -> None:
    for name in ("transitions.npz", "dqn.ckpt", "collect.json", "collect.png", "c.rrd"):
        assert (collected / name).stat().st_size > 0, name
    summary = json.loads((collected / "collect.json").read_text())
    assert summary["metadata"]["task"] == "stack2"
    assert summary["metadata"]["grid_size"] == 3 and summary["metadata"]["resolution"] == 84
    assert summary["num_transitions"] == 150 and summary["env_steps"] >= 150
    assert len(summary["curve"]["returns"]) == summary["episodes"]
    assert not list(collected.glob("*.tmp"))


def test_partition_cli_reports_quotient_and_success(collected: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "p"
    assert partition.main([str(collected / "transitions.npz"), "--tiny", "--out", str(out),
                           "--no-progress", "--rerun", str(out / "p.rrd")]) == 0
    res = json.loads((out / "partition.json").read_text())
    q = res["quotient"]
    assert q["num_blocks"] >= 2 and q["num_states"] >= 2  # at least the goal split off
    assert any(a["reward"] == 10.0 for a in q["actions"])
    ev = res["evaluation"]
    assert ev["episodes"] == 3 and len(ev["rewards"]) == 3
    assert 0.0 <= ev["success_rate"] <= 1.0 and ev["mean_reward"] == pytest.approx(sum(ev["rewards"]) / 3)
    assert (out / "partition.png").stat().st_size > 0 and (out / "p.rrd").stat().st_size > 0
    assert "quotient MDP" in capsys.readouterr().out


def test_transfer_cli_runs_three_methods(collected: Path, tmp_path: Path) -> None:
    out = tmp_path / "t"
    assert transfer.main(["--source-task", "grid-stack", "--source-num-pucks", "2",
                          "--target-task", "grid-stack", "--target-num-pucks", "3", "--grid-size", "3",
                          "--source-data", str(collected / "transitions.npz"), "--tiny",
                          "--out", str(out), "--no-progress", "--rerun", str(out / "options.rrd"),
                          "--rerun-episodes", "0,1"]) == 0
    res = json.loads((out / "transfer.json").read_text())
    assert (out / "options.rrd").stat().st_size > 1000  # the options agent's first two episodes
    assert set(res["results"]) == {"options", "dqn", "dqn_shared_weights"}
    assert res["num_options"] >= 2
    for r in res["results"].values():
        assert r["episodes"] >= 1 and r["curve"]["end_steps"][-1] >= 80
        assert "steps_to_threshold" in r
    assert len(res["results"]["options"]["option_values"]) == res["num_options"] + 1
    assert res["target"]["task"] == "stack3"
    assert (out / "transfer.png").stat().st_size > 0


def test_partition_refuses_dataset_of_another_task(collected: Path, tmp_path: Path, capsys) -> None:
    msg = run_error(capsys, partition.main, [str(collected / "transitions.npz"), "--tiny", "--task",
                                             "grid-stack", "--num-pucks", "3", "--grid-size", "3",
                                             "--out", str(tmp_path / "x"), "--no-progress"])
    assert "MetadataMismatchError" in msg and "stack2" in msg and "stack3" in msg
    assert not (tmp_path / "x").exists()


def test_partition_refuses_dataset_of_another_resolution(collected: Path, tmp_path: Path, capsys) -> None:
    msg = run_error(capsys, partition.main, [str(collected / "transitions.npz"), "--tiny", "--task",
                                             "grid-stack", "--num-pucks", "2", "--grid-size", "4",
                                             "--out", str(tmp_path / "x"), "--no-progress"])
    assert "grid_size" in msg or "resolution" in msg


def test_transfer_refuses_source_dataset_of_another_task(collected: Path, tmp_path: Path, capsys) -> None:
    msg = run_error(capsys, transfer.main, [
        "--source-task", "grid-stack", "--source-num-pucks", "3", "--target-task", "grid-stack",
        "--target-num-pucks", "3", "--grid-size", "3", "--source-data", str(collected / "transitions.npz"),
        "--tiny", "--out", str(tmp_path / "x"), "--no-progress"])
    assert "stack2" in msg and "stack3" in msg


def test_unknown_task_names_the_task(collected: Path, tmp_path: Path, capsys) -> None:
    msg = run_error(capsys, collect.main, ["--task", "pucks/Juggle-v0", "--tiny", "--out",
                                           str(tmp_path / "x"), "--no-progress"])
    assert "UnknownTaskError" in msg and "pucks/Juggle-v0" in msg
    with pytest.raises(UnknownTaskError, match="nope"):
        TaskSpec("nope")


def test_corrupt_dataset_is_refused(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    msg = run_error(capsys, partition.main, [str(bad), "--tiny", "--out", str(tmp_path / "x"), "--no-progress"])
    assert "DatasetFormatError" in msg and "bad.npz" in msg


def test_transfer_refuses_incompatible_checkpoint(collected: Path, tmp_path: Path, capsys) -> None:
    other = TaskSpec("grid-stack", num_pucks=2, grid_size=4).make()
    ckpt = tmp_path / "grid4.ckpt"
    DQNAgent.for_env(other, DQNConfig.tiny(), seed=0).save_checkpoint(ckpt)
    msg = run_error(capsys, transfer.main, [
        "--source-task", "grid-stack", "--source-num-pucks", "2", "--target-task", "grid-stack",
        "--target-num-pucks", "3", "--grid-size", "3", "--source-data", str(collected / "transitions.npz"),
        "--source-checkpoint", str(ckpt), "--methods", "dqn_shared_weights", "--tiny",
        "--out", str(tmp_path / "x"), "--no-progress"])
    assert "CheckpointMismatchError" in msg and "grid4.ckpt" in msg
    assert not (tmp_path / "x").exists()


def test_collect_resumed_from_a_checkpoint_equals_an_uninterrupted_run(tmp_path):
    import dataclasses

    import gymnasium

    from experiments.pipeline import CollectConfig, collect

    def env():
        return gymnasium.make("pucks/GridStack-v0", grid_size=2, num_pucks=2)

    config = dataclasses.replace(CollectConfig.tiny(), checkpoint_every=2)
    whole = collect(env(), config, seed=5, checkpoint_path=tmp_path / "whole.ckpt")
    # stop early (a shorter run writes the same checkpoints up to its end), then resume
    part = tmp_path / "part.ckpt"
    collect(env(), dataclasses.replace(config, steps=60), seed=5, checkpoint_path=part)
    resumed = collect(env(), config, seed=5, checkpoint_path=part, resume=True)
    a, b = whole.transitions, resumed.transitions
    assert np.array_equal(a.actions, b.actions) and np.array_equal(a.rewards, b.rewards)
    assert np.array_equal(a.states["heightmap"], b.states["heightmap"])
    assert whole.summary["curve"] == resumed.summary["curve"]
    for p, q in zip(whole.agent.online.parameters(), resumed.agent.online.parameters()):
        assert torch.equal(p, q)


def test_step_checkpoints_write_every_checkpoint_interval_steps(tmp_path, monkeypatch):
    """With ``step_checkpoints`` a collection whose config checkpoints only at the end writes one
    at the first episode end after every ``checkpoint_interval`` env steps (and at the end)."""
    import dataclasses

    import gymnasium

    from agents.dqn import DQNAgent
    from experiments.pipeline import CollectConfig, collect

    config = CollectConfig.tiny()
    config = dataclasses.replace(config, dqn=dataclasses.replace(config.dqn, checkpoint_interval=40))
    saved: list[int] = []
    original = DQNAgent.save_checkpoint

    def counting(self, path):
        saved.append(self.env_steps)
        return original(self, path)

    monkeypatch.setattr(DQNAgent, "save_checkpoint", counting)
    env = gymnasium.make("pucks/GridStack-v0", grid_size=2, num_pucks=2)
    collect(env, config, seed=5, checkpoint_path=tmp_path / "a.ckpt")
    assert len(saved) == 1 and saved[0] >= config.steps  # the config's cadence: the end only
    saved.clear()
    collect(env, config, seed=5, checkpoint_path=tmp_path / "b.ckpt", step_checkpoints=True)
    assert len(saved) >= config.steps // 40 and saved[-1] >= config.steps
    assert all(later - earlier >= 1 for earlier, later in zip(saved, saved[1:]))


def test_collect_with_an_episode_budget_stops_at_that_many_episodes():
    import dataclasses

    import gymnasium

    from experiments.pipeline import CollectConfig, PipelineError, collect

    env = gymnasium.make("pucks/GridStack-v0", grid_size=2, num_pucks=2)
    config = dataclasses.replace(CollectConfig.tiny(), steps=5_000, episodes=6)
    result = collect(env, config, seed=1)
    assert result.agent.episodes == 6 and result.agent.env_steps < 5_000
    assert len(result.transitions) == result.agent.env_steps  # fewer than num_transitions: all kept
    with pytest.raises(PipelineError, match="episodes must be >= 1"):
        dataclasses.replace(config, episodes=0)


def test_scripted_epsilon_adds_random_actions_to_the_solvers_episodes_only_when_set():
    import dataclasses

    import gymnasium

    from experiments.campaign import jsonable
    from experiments.pipeline import CollectConfig, PipelineError, collect

    def run(epsilon):
        env = gymnasium.make("pucks/GridStack-v0", grid_size=3, num_pucks=2)
        no_learning = dataclasses.replace(CollectConfig.tiny().dqn, learning_starts=10**9)
        config = dataclasses.replace(CollectConfig.tiny(), steps=300, num_transitions=300, scripted_fraction=1.0,
                                     dqn=no_learning, scripted_epsilon=epsilon)
        return collect(env, config, seed=2).transitions

    solver, noisy, random = run(0.0), run(0.3), run(1.0)
    baseline = dataclasses.replace(CollectConfig.tiny(), scripted_fraction=1.0)
    assert "scripted_epsilon" not in jsonable(baseline)  # datasets made before the option keep their fingerprint
    assert jsonable(dataclasses.replace(baseline, scripted_epsilon=0.3))["scripted_epsilon"] == 0.3
    # the solver reaches the goal every few steps; its noisy episodes less often; uniform actions rarely
    assert solver.dones.sum() > noisy.dones.sum() > random.dones.sum()
    assert not np.array_equal(solver.actions, noisy.actions)
    with pytest.raises(PipelineError, match="scripted_epsilon must be in \\[0, 1\\], got 1.5"):
        dataclasses.replace(baseline, scripted_epsilon=1.5)
