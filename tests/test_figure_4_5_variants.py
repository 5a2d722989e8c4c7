"""Choosing a Figure 4.5 variant and cell on the selection seed across campaigns' reports."""

from __future__ import annotations

import json

import pytest

from experiments.campaign import CampaignError
from experiments.report.variants import choose_variants, text_lines
from scripts.figure_4_5_variants import main


def _cell(ta, tc, selection, rewards):
    return {"size_threshold": ta, "confidence_threshold": tc, "min_block_area": 1, "selection_reward": selection,
            "rewards": rewards, "seeds": list(range(len(rewards))), "n": len(rewards),
            "mean_reward": sum(rewards) / len(rewards) if rewards else None, "std_reward": 0.0 if rewards else None,
            "num_sa_blocks": [5] * len(rewards), "num_state_blocks": [6] * len(rewards), "cell_core_s": []}


def _chosen(cells):
    """The report's ``chosen_cell`` entry: its best selection-seed cell, the first in grid order on ties."""
    scored = [c for c in cells if c["selection_reward"] is not None]
    return {"1": max(scored, key=lambda c: c["selection_reward"]) if scored else None}


def _report(grid: dict[str, dict[tuple[int, float], tuple[float | None, list[float]]]], seed: int = 100):
    tasks = {}
    for task, cells in grid.items():
        rows = [_cell(ta, tc, sel, rw) for (ta, tc), (sel, rw) in cells.items()]
        tasks[task] = {"selection_seed": seed, "references": {"random": {"mean_reward": 0.1}}, "cells": rows,
                       "chosen_cell": _chosen(rows)}
    return {"config": {}, "scale": {"resolution": 56}, "tasks": tasks}


GRID_A = {"stack": {(100, 0.5): (9.0, [8.0, 9.0]), (100, 0.9): (10.0, [10.0, 9.0]),
                    (200, 0.5): (9.0, [7.0]), (200, 0.9): (10.0, [9.0])},
          "component": {(100, 0.5): (6.0, [5.0]), (100, 0.9): (0.4, [1.0]), (200, 0.5): (6.0, [6.0]),
                        (200, 0.9): (None, [])}}
GRID_B = {"stack": {(100, 0.5): (10.0, [4.0]), (200, 0.5): (8.0, [8.0])},
          "component": {(100, 0.5): (7.8, [8.4]), (100, 0.9): (0.0, [5.6]), (200, 0.5): (7.2, [7.0])}}


def test_each_task_takes_the_variant_and_cell_its_selection_seed_scores_highest():
    doc = choose_variants({"a": _report(GRID_A), "b": _report(GRID_B)})
    stack, component = doc["tasks"]["stack"], doc["tasks"]["component"]
    # stack: a's (100, 0.9) and b's (100, 0.5) tie at 10.0 on the selection seed: the first named
    # variant wins, and within it the first cell in grid order; the reported seeds do not choose
    assert (stack["variant"], stack["cell"]["size_threshold"], stack["cell"]["confidence_threshold"]) == ("a", 100, 0.9)
    assert stack["cell"]["rewards"] == [10.0, 9.0]
    assert stack["neighbours"]["T_a"]["size_threshold"] == 200 and stack["neighbours"]["T_a"]["confidence_threshold"] == 0.9
    assert stack["neighbours"]["T_c"]["confidence_threshold"] == 0.5 and stack["neighbours"]["T_c"]["size_threshold"] == 100
    assert component["variant"] == "b" and component["cell"]["mean_reward"] == 8.4
    assert component["each_variants_choice"]["a"]["selection_reward"] == 6.0
    # the largest T_a has no larger neighbour: the smaller one stands in
    doc_b = choose_variants({"b": _report(GRID_B)})
    assert doc_b["tasks"]["stack"]["neighbours"]["T_a"]["size_threshold"] == 200
    assert doc_b["tasks"]["stack"]["neighbours"]["T_c"] is None  # b's stack grid has one T_c at T_a 100
    assert any("no reported seed" not in line and line.startswith("component: b") for line in text_lines(doc))


def test_bad_inputs_are_refused_by_name():
    with pytest.raises(CampaignError, match="at least one report"):
        choose_variants({})
    with pytest.raises(CampaignError, match="different selection seeds"):
        choose_variants({"a": _report(GRID_A), "b": _report(GRID_B, seed=7)})
    with pytest.raises(CampaignError, match="'stairs'"):
        choose_variants({"a": _report({"stairs": {(100, 0.5): (None, [1.0])}})})


def test_the_command_line_publishes_json_and_png(tmp_path, capsys):
    paths = []
    for name, grid in (("a", GRID_A), ("b", GRID_B)):
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(_report(grid)))
        paths.append(f"{name}={path}")
    assert main([*paths, "--publish", "picked", "--publish-dir", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "picked.json").read_text())
    assert doc["tasks"]["component"]["variant"] == "b" and (tmp_path / "picked.png").stat().st_size > 0
    assert doc["reports"] == {"a": str(tmp_path / "a.json"), "b": str(tmp_path / "b.json")}
    assert "stack: a, T_a=100 T_c=0.9" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main([f"c={tmp_path / 'missing.json'}", "--publish-dir", str(tmp_path)])
    assert "missing.json" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["no-equals-sign", "--publish-dir", str(tmp_path)])
    assert "'no-equals-sign'" in capsys.readouterr().err
