"""The README's generated results tables (experiments.report.readme, scripts.readme_results)."""

from __future__ import annotations

import json
import shutil

import pytest

from experiments.report import publish
from experiments.report import readme as readme_module
from experiments.report.readme import (BLOCKS, README, RESULTS_DIR, ReadmeBlockError, block_names, figure_4_5_table,
                                       generate, regenerate, replace_block)
from scripts import readme_results


def test_the_readme_shows_the_published_reports() -> None:
    """Every generated block of README.md is what the committed reports make: the README's results
    are the records' results (run ``python -m scripts.readme_results`` after publishing by hand)."""
    text = README.read_text()
    assert block_names(text) == [b.name for b in BLOCKS]
    _, stale = regenerate(text, RESULTS_DIR)
    assert not stale, f"README.md's generated blocks {stale} differ from benchmarks/results: run " \
                      "python -m scripts.readme_results"


def test_a_block_is_replaced_between_its_markers_only() -> None:
    text = ("intro\n<!-- BEGIN GENERATED: t (python -m scripts.readme_results) -->\nold\nrows\n"
            "<!-- END GENERATED: t -->\noutro\n")
    new = replace_block(text, "t", ["| a |", "| b |"])
    assert new == ("intro\n<!-- BEGIN GENERATED: t (python -m scripts.readme_results) -->\n| a |\n| b |\n"
                   "<!-- END GENERATED: t -->\noutro\n")
    assert replace_block(new, "t", ["| a |", "| b |"]) == new  # idempotent


@pytest.mark.parametrize("text, needle", [
    ("no markers at all\n", "has 0 and 0"),
    ("<!-- BEGIN GENERATED: t (python -m scripts.readme_results) -->\n", "has 1 and 0"),
    ("<!-- END GENERATED: t -->\n<!-- BEGIN GENERATED: t (python -m scripts.readme_results) -->\n", "before"),
])
def test_bad_markers_are_named(text: str, needle: str) -> None:
    with pytest.raises(ReadmeBlockError, match=needle) as err:
        replace_block(text, "t", ["x"])
    assert "'t'" in str(err.value)


def _grid_doc(task_cells: dict[str, dict | None], seeds: int = 5) -> dict:
    refs = {"random": {"mean_reward": 0.2}, "scripted": {"mean_reward": 10.0}}
    return {"scale": {"seeds": seeds},
            "tasks": {t: {"chosen_cell": {"1": c}, "selection_seed": 100, "references": refs}
                      for t, c in task_cells.items()}}


def test_figure_4_5_table_reads_each_columns_chosen_cell(tmp_path) -> None:
    """A complete cell shows mean +- std and the cell, bold at >= 9; a cell chosen whose reported
    seeds are to come says so, and a cell leading a selection still under way says that; a task
    with no chosen cell is pending; a missing report is not run."""
    cell = {"size_threshold": 100, "confidence_threshold": 0.5, "mean_reward": 9.5, "std_reward": 0.5, "n": 5}
    partial = dict(cell, mean_reward=6.0, std_reward=1.0, n=2)
    chosen_only = dict(cell, mean_reward=None, std_reward=None, n=0, selection_reward=7.8,
                       selection_cells_scored=4, selection_cells=4)
    leading = dict(chosen_only, selection_reward=6.0, selection_cells_scored=1)
    (tmp_path / "figure_4_5.json").write_text(json.dumps(_grid_doc({"stack": cell, "component": partial,
                                                                    "stairs": None})))
    (tmp_path / "figure_4_5_faithful.json").write_text(json.dumps(_grid_doc({"stack": chosen_only,
                                                                             "stairs": leading})))
    lines = figure_4_5_table(tmp_path)
    body = {line.split(" | ")[0].lstrip("| "): line.split(" | ")[1:] for line in lines[2:]}
    thesis_method = next(v for k, v in body.items() if "figure_4_5.json" in k)
    assert thesis_method[0] == "**9.50 +- 0.50** (5 seeds; T_a 100, T_c 0.5)"
    assert thesis_method[1] == "6.00 +- 1.00 (2 of 5 seeds so far; T_a 100, T_c 0.5)"
    assert thesis_method[2].rstrip(" |") == "pending"
    faithful = next(v for k, v in body.items() if "figure_4_5_faithful.json" in k)
    assert faithful[0] == "pending (seed 100 chose T_a 100, T_c 0.5: 7.8)"
    assert faithful[1] == "not run"
    # a selection seed that has scored 1 of the 4 cells has not chosen yet: the README says which leads
    leading_text = "pending (seed 100 leads with T_a 100, T_c 0.5: 6.0, 1 of 4 cells scored)"
    assert faithful[2].rstrip(" |") == leading_text
    beyond = next(v for k, v in body.items() if "figure_4_5_beyond.json" in k)
    assert [c.rstrip(" |") for c in beyond] == ["not run"] * 3
    assert lines[-1].endswith("| 0.20 / 10.00 | 0.20 / 10.00 | 0.20 / 10.00 |")


def test_publishing_a_readme_source_refreshes_the_readme(tmp_path, monkeypatch) -> None:
    """Publishing a report the README is made from, into the results folder, rewrites the block it
    feeds; publishing anywhere else leaves the README alone."""
    results = tmp_path / "benchmarks" / "results"
    results.mkdir(parents=True)
    for block in BLOCKS:
        for stem in block.sources:
            if (RESULTS_DIR / f"{stem}.json").exists():
                shutil.copy(RESULTS_DIR / f"{stem}.json", results / f"{stem}.json")
    readme = tmp_path / "README.md"
    readme.write_text(generate(README.read_text(), results))
    monkeypatch.setattr(readme_module, "RESULTS_DIR", results)
    monkeypatch.setattr(readme_module, "README", readme)
    doc = json.loads((results / "table_4_1_settled_g.json").read_text())
    doc["rows"][0]["status"] = "a status only this test writes"
    publish([tmp_path / "elsewhere" / "table_4_1_settled_g"], doc, lambda path: path.write_bytes(b""))
    assert "a status only this test writes" not in readme.read_text()
    publish([results / "table_4_1_settled_g"], doc, lambda path: path.write_bytes(b""))
    assert "a status only this test writes" in readme.read_text()


def test_the_command_checks_and_rewrites(tmp_path, capsys) -> None:
    readme = tmp_path / "README.md"
    stale = README.read_text().replace("| 2 puck stack to 3 puck stack |", "| a stale row |", 1)
    readme.write_text(stale)
    assert readme_results.main(["--readme", str(readme), "--check"]) == 1
    assert "table-4-1" in capsys.readouterr().err
    assert readme_results.main(["--readme", str(readme)]) == 0
    assert readme_results.main(["--readme", str(readme), "--check"]) == 0
    assert readme.read_text() == README.read_text()
    readme.write_text("no blocks\n")
    assert readme_results.main(["--readme", str(readme)]) == 2
    assert "figure-4-5" in capsys.readouterr().err
