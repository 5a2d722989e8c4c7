"""benchmarks.options_vs_dqn on a tiny budget: both agents run, the oracle's options reach the goal."""

from __future__ import annotations

import pytest

from benchmarks.options_vs_dqn import GridOracle, main, run, stacking_quotient


def test_the_script_runs_both_agents_and_counts_their_goals(capsys) -> None:
    rows = main(["--grid", "3", "--pucks", "2", "--steps", "60", "--seeds", "1"])
    assert [r["method"] for r in rows] == ["options", "dqn"]
    for r in rows:
        assert 0 <= r["goals"] <= r["episodes"] and 0.0 <= r["last50"] <= 1.0
    # the oracle's goal option makes the 2-stack itself: options reach the goal in most episodes
    assert rows[0]["goals"] >= rows[0]["episodes"] // 2
    assert "options  seed 0" in capsys.readouterr().out


def test_bad_sizes_are_refused(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["--grid", "1"])
    assert "grid=1" in capsys.readouterr().err


def test_the_oracle_quotient_is_the_two_stack_one() -> None:
    q = stacking_quotient()
    assert q.num_states == 3 and q.num_blocks == 4 and GridOracle(3).num_actions == 9
    assert callable(run)
