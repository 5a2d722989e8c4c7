"""scripts.transfer_table (Table 4.1): tiny end-to-end run, caching, resume, determinism, statistics."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments.jobs import read_results
from experiments.transfer_table import TABLE_4_1, TRIALS_FILE, TableConfig, TableError, success_curve, welch_p
from scripts import transfer_table


def _run(out, *extra):
    return transfer_table.main(["--tiny", "--no-progress", "--out", str(out), *extra])


@pytest.fixture(scope="module")
def two_rows(tmp_path_factory):
    """Two rows with the same source task, one trial each."""
    out = tmp_path_factory.mktemp("table")
    return out, _run(out, "--rows", "stack2-stack3,stack2-stairs3")


def test_tiny_table_writes_the_schema_and_shares_the_source(two_rows):
    out, stats = two_rows
    assert stats.total_jobs == 6 and stats.new_jobs == 6
    doc = json.loads((out / "table_4_1.json").read_text())
    assert [r["key"] for r in doc["rows"]] == ["stack2-stack3", "stack2-stairs3"]
    first = doc["rows"][0]
    assert set(first["trials"]) == {"options", "dqn", "shared_weights"}
    for runs in first["trials"].values():
        assert len(runs) == 1 and (runs[0] is None or runs[0] > 0)
    assert set(first["p_values"]) == {"options_vs_dqn", "options_vs_shared_weights"}
    assert first["thesis"]["dqn"] == {"mean": 5335, "std": 1540} and first["status"] == "complete"
    assert first["scale"]["resolution"] == 32 and first["scale"]["trials"] == 1
    sources = sorted(p.name for p in (out / "sources").iterdir())
    assert sum(n.endswith(".npz") for n in sources) == 1  # one dataset for the shared source task
    assert sum(n.endswith("_dqn.pt") for n in sources) == 1
    assert sum(n.endswith(".pkl") for n in sources) == 1  # one partition for (source, trial 0)
    assert (out / "table_4_1.png").stat().st_size > 1000


def test_resume_does_nothing_new_and_a_fresh_pool_run_gives_the_same_values(two_rows, tmp_path):
    out, first = two_rows
    again = _run(out, "--rows", "stack2-stack3,stack2-stairs3")
    assert again.new_jobs == 0 and again.skipped_jobs == 6
    lines = (out / TRIALS_FILE).read_text().splitlines()
    (tmp_path / TRIALS_FILE).write_text("\n".join(lines[:4]) + "\n" + lines[4][:20])  # a torn append
    resumed = _run(tmp_path, "--rows", "stack2-stack3,stack2-stairs3", "--workers", "1")
    assert resumed.new_jobs == 2 and resumed.skipped_jobs == 4
    key = lambda r: (r["row"], r["method"])
    assert {key(r): r["successes"] for r in resumed.rows} == {key(r): r["successes"] for r in first.rows}
    assert len(read_results(tmp_path / TRIALS_FILE)) == 6


def test_other_settings_refuse_the_results_file(two_rows):
    out, _ = two_rows
    with pytest.raises(SystemExit):
        _run(out, "--rows", "stack2-stack3", "--target-steps", "90")


@pytest.mark.parametrize("argv, needle", [
    (["--rows", "stack2-nosuch"], "stack2-nosuch"),
    (["--methods", "options,magic"], "magic"),
    (["--scripted-fraction", "1.5"], "1.5"),
])
def test_bad_input_names_the_value(tmp_path, capsys, argv, needle):
    with pytest.raises(SystemExit) as exc:
        transfer_table.main(["--tiny", "--no-progress", "--out", str(tmp_path), *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and needle in err
    assert not (tmp_path / TRIALS_FILE).exists()


def test_welch_p_value_and_the_rows():
    from scipy import stats

    a, b = [2500.0, 2600.0, 2400.0], [5000.0, 5600.0, 5300.0, 4900.0]
    assert welch_p(a, b) == pytest.approx(stats.ttest_ind(a, b, equal_var=False).pvalue)
    assert welch_p(a, b) < 0.01 and welch_p([1.0], b) is None
    assert len(TABLE_4_1) == 11 and len({r.key for r in TABLE_4_1}) == 11
    with pytest.raises(TableError, match="source_transitions=50"):
        TableConfig(source_steps=40, source_transitions=50)


def test_success_curve_reads_the_window_rate_at_each_step():
    curve = success_curve([10, 20, 30, 40], [False, True, True, True], np.array([5, 10, 35, 40]), window=2)
    assert curve.tolist() == [0.0, 0.0, 1.0, 1.0]


def test_figure_4_2_runs_in_the_grid_world_with_the_goal_option(tmp_path):
    stats = transfer_table.main(["--tiny", "--no-progress", "--out", str(tmp_path), "--grid-size", "3",
                                 "--methods", "options,goal_option,dqn", "--source-steps", "300",
                                 "--source-transitions", "300", "--scripted-fraction", "0.5"])
    doc = json.loads((tmp_path / "figure_4_2.json").read_text())
    assert doc["experiment"].startswith("thesis Figure 4.2") and doc["rows"][0]["scale"]["grid_size"] == 3
    goal = [r for r in stats.rows if r["method"] == "goal_option"]
    assert len(goal) == 1
    if "skipped" not in goal[0]:  # the goal option exists: it ran, with one option only
        assert goal[0]["num_options"] == 1 and len(goal[0]["returns"]) == goal[0]["episodes"]
    assert (tmp_path / "figure_4_2.png").stat().st_size > 1000
