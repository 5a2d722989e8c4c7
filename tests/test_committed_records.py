"""The committed campaigns' records still count as finished under today's code.

A record is finished when its job's fingerprint, computed from the config, matches the one it was
written with. A new switch that enters a fingerprint at its default (a dataclass field without
``OMIT_AT_DEFAULT``, say) would silently orphan every record and restart hours of campaign work;
these tests fail instead.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from experiments.campaign import read_records
from experiments.figure_4_5 import LEDGER_FILE as CELLS, SweepConfig, finished_cells
from experiments.table_4_1 import LEDGER_FILE as TRIALS, TableConfig, finished_trials

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"


def _records(folder: str, ledger: str, kind: str) -> list[dict]:
    return [r for r in read_records(RESULTS / folder / ledger) if r.get("kind") == kind]


@pytest.mark.parametrize("folder, config", [
    ("table_4_1", TableConfig()),
    ("table_4_1_settled_g", TableConfig.settled_g()),
    ("figure_4_2", TableConfig.figure_4_2()),
])
def test_every_committed_transfer_trial_is_finished_under_its_preset(folder, config):
    trials = _records(folder, TRIALS, "trial")
    assert trials, f"no committed trials in {folder}"
    assert finished_trials(config, RESULTS / folder) == len(trials)


@pytest.mark.parametrize("folder, config, at_least", [
    ("figure_4_5_faithful", SweepConfig(train_steps=1500, selection_seed=100, size_thresholds=(100, 200),
                                        confidence_thresholds=(0.5, 0.9)), None),
    ("figure_4_5_context", SweepConfig.context(), 34),
    ("figure_4_5_scripted_epsilon", SweepConfig.settled_g(min_block_areas=(8,)), 57),
    ("figure_4_5_ungated", SweepConfig.settled_g(min_block_areas=(8,), acting_confidence_rule="original",
                                                 extra_policies=("proportional/ours",), reported_cells="chosen"), None),
])
def test_the_committed_figure_4_5_cells_are_finished_under_their_commands(folder, config, at_least):
    """The faithful column's every cell; the two beyond columns' cells of the command given here
    (their ledgers also hold cells of other grids), as many as when this test was written or more."""
    cells = _records(folder, CELLS, "cell")
    finished = finished_cells(config, RESULTS / folder)
    assert finished == len(cells) if at_least is None else finished >= at_least
