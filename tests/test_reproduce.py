"""scripts.reproduce: one command per thesis experiment, its defaults overridable."""

from __future__ import annotations

import json

import pytest

from scripts import reproduce


def test_unknown_experiment_names_the_value(capsys):
    with pytest.raises(SystemExit) as exc:
        reproduce.main(["figure-9-9"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "figure-9-9" in err and "figure-4-5" in err and "table-4-1" in err


def test_a_given_flag_wins_over_the_experiment_default(tmp_path):
    stats = reproduce.main(["figure-4-5", "--tiny", "--no-progress", "--out", str(tmp_path / "g"),
                            "--publish-dir", str(tmp_path / "pub")])
    assert stats.new_cells == 2
    doc = json.loads((tmp_path / "pub" / "figure_4_5.json").read_text())  # the default --publish name
    assert doc["experiment"].startswith("thesis Figure 4.5")
    assert (tmp_path / "g" / "grid_search.json").exists() and not (tmp_path / "runs").exists()
