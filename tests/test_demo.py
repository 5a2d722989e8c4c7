"""The demo's tiny configuration end to end (kinematic world only): files, overwrite, Ctrl-C."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from scripts import demo


EXPECTED = {"summary.json", "partition.png", "collect.png", "demo.rrd"}


def test_tiny_demo_runs_end_to_end_and_reruns_cleanly(tmp_path: Path, capsys) -> None:
    out = tmp_path / "demo"
    assert demo.main(["--tiny", "--seed", "1", "--out", str(out), "--no-progress"]) == 0
    assert {p.name for p in out.iterdir()} == EXPECTED
    for name in EXPECTED:
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    q = summary["quotient"]
    assert q["num_states"] == len(q["states"]) >= 2 and q["num_blocks"] == len(q["actions"]) >= 2
    assert sum(a["size"] for a in q["actions"]) == summary["collect"]["num_transitions"]
    assert summary["kinematic"]["episodes"] == 3
    assert 0.0 <= summary["kinematic"]["success_rate"] <= 1.0
    assert summary["arm"] is None  # tiny: kinematic world only
    assert summary["metadata"]["task"] == "stack2" and summary["metadata"]["resolution"] == 84
    printed = capsys.readouterr().out
    assert "quotient MDP:" in printed and "kinematic world: success" in printed

    # a second run replaces the folder as a whole and leaves no temporary folders behind
    (out / "stale.txt").write_text("from an older run")
    assert demo.main(["--tiny", "--seed", "2", "--out", str(out), "--no-progress", "--no-rerun"]) == 0
    assert {p.name for p in out.iterdir()} == EXPECTED - {"demo.rrd"}
    assert json.loads((out / "summary.json").read_text())["seed"] == 2
    assert [p.name for p in tmp_path.iterdir()] == ["demo"]


def test_interrupted_demo_leaves_no_half_written_files(tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "demo"

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(demo, "plot_partition", interrupt)  # Ctrl-C after collection and OPI
    with pytest.raises(SystemExit) as exc:
        demo.main(["--tiny", "--out", str(out), "--no-progress"])
    assert exc.value.code == 130
    assert list(tmp_path.iterdir()) == []  # neither the output nor a temporary folder


def test_the_main_job_runs_on_pixel_actions_and_the_grid_is_a_flag() -> None:
    from scripts.demo import DemoConfig, build_parser

    pixel = DemoConfig()
    assert not pixel.task.is_grid and pixel.task.resolution == 48 and pixel.arm_episodes > 0
    assert DemoConfig.grid().task.is_grid
    assert build_parser().parse_args(["--grid"]).grid
