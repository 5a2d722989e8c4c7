"""Predictions committed before their outcomes (experiments.report.predictions)."""

from __future__ import annotations

import json
import re

import pytest

from experiments.report.predictions import (PREDICTIONS_FILE, PredictionError, grade, load_predictions,
                                            parse_predictions, tally)
from experiments.report.table_4_1 import markdown

BASE = {"basis": "a reading", "committed": "2026-12-25T02:32", "commit": "235ed98"}


def _doc(*entries: dict) -> dict:
    return {"predictions": [dict(BASE, **e) for e in entries]}


def test_each_claim_is_graded_on_the_trials_steps() -> None:
    predictions = parse_predictions(_doc(
        {"id": "r", "key": "trial/a/t0/options", "claim": "reaches"},
        {"id": "n", "key": "trial/a/t0/options", "claim": "never"},
        {"id": "late", "key": "trial/a/t1/options", "claim": "never_or_after", "after_steps": 27900},
        {"id": "early", "key": "trial/a/t2/options", "claim": "never_or_after", "after_steps": 27900},
        {"id": "never", "key": "trial/a/t3/options", "claim": "never_or_after", "after_steps": 27900},
        {"id": "wait", "key": "trial/a/t4/options", "claim": "reaches"}))
    records = [{"key": "trial/a/t0/options", "steps_to_threshold": 12525},
               {"key": "trial/a/t1/options", "steps_to_threshold": 28033},
               {"key": "trial/a/t2/options", "steps_to_threshold": 27899},
               {"key": "trial/a/t3/options", "steps_to_threshold": None}]
    graded = {g["id"]: g for g in grade(predictions, records)}
    assert {i: g["outcome"] for i, g in graded.items()} == {
        "r": "held", "n": "failed", "late": "held", "early": "failed", "never": "held", "wait": "pending"}
    assert graded["late"]["steps"] == 28033 and graded["wait"]["steps"] is None
    assert tally(list(graded.values())) == "3 held, 2 failed, 1 pending"


@pytest.mark.parametrize("entry, needle", [
    ({"id": "x", "key": "k", "claim": "soon"}, "claim 'soon' is not one of"),
    ({"id": "x", "key": "k", "claim": "never_or_after"}, "after_steps goes with"),
    ({"id": "x", "key": "k", "claim": "reaches", "after_steps": 5}, "after_steps goes with"),
    ({"id": "x", "key": "k", "claim": "never_or_after", "after_steps": -3}, "positive integer, got -3"),
    ({"id": "x", "key": "", "claim": "reaches"}, "missing or empty key"),
    ({"id": "x", "key": "k", "claim": "reaches", "why": "?"}, "unknown fields ['why']"),
])
def test_a_bad_prediction_is_named(entry: dict, needle: str) -> None:
    with pytest.raises(PredictionError, match=re.escape(needle)) as err:
        parse_predictions(_doc(entry), "p.json")
    assert "p.json: prediction 0 ('x')" in str(err.value)


def test_repeated_ids_and_bad_files_are_refused(tmp_path) -> None:
    with pytest.raises(PredictionError, match=r"ids repeated: \['x'\]"):
        parse_predictions(_doc({"id": "x", "key": "a", "claim": "never"}, {"id": "x", "key": "b", "claim": "never"}))
    assert load_predictions(tmp_path) is None
    (tmp_path / PREDICTIONS_FILE).write_text("{not json")
    with pytest.raises(PredictionError, match="not valid JSON"):
        load_predictions(tmp_path)
    (tmp_path / PREDICTIONS_FILE).write_text(json.dumps([1]))
    with pytest.raises(PredictionError, match="'predictions' list"):
        load_predictions(tmp_path)


@pytest.mark.parametrize("campaign, preset", [("table_4_1_settled_g", "settled_g"), ("table_4_1", None)])
def test_the_committed_predictions_load_and_the_report_grades_them(campaign: str, preset: str | None) -> None:
    """Each campaign's committed predictions file parses, names only trials its preset runs, and
    its published report carries every prediction graded."""
    from pathlib import Path

    from experiments.table_4_1 import TableConfig

    predictions = load_predictions(Path("benchmarks/results") / campaign)
    assert predictions
    config = TableConfig() if preset is None else getattr(TableConfig, preset)()
    assert {p.key for p in predictions} <= {t.key for t in config.trials()}
    doc = json.loads((Path("benchmarks/results") / f"{campaign}.json").read_text())
    assert [g["id"] for g in doc["predictions"]] == [p.id for p in predictions]
    text = markdown(doc)
    assert "## Predictions committed before their outcomes" in text
    assert all(f"`{p.key}`" in text for p in predictions)
