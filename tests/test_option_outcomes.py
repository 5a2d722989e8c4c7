"""benchmarks/option_outcomes.py: options run alone, judged by the world, not by g."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks import option_outcomes
from sim.state import WorldState


def test_exact_options_do_in_the_world_what_g_says(tmp_path):
    """With the exact 2-stack quotient and the rule oracle, each option's world outcome is its
    target: the holding option leaves a puck in the hand, the goal option a 2-stack of 3 pucks."""
    out = tmp_path / "outcomes.json"
    summary = option_outcomes.main(["--oracle", "--task", "stack", "--pucks", "3", "--resolution", "48",
                                    "--episodes", "4", "--seed", "3", "--out", str(out)])
    by_target = {s["target"]: s for s in summary}
    assert set(by_target) == {0, 1, 2}  # hand empty, holding, the source's goal
    holding, goal = by_target[1], by_target[2]
    assert holding["reached"] == 4 and all(o["holding"] == 1 for o in holding["outcomes"])
    assert goal["target_is_terminal"] and goal["reached"] == 4
    assert goal["outcomes"] == [{"stack_heights": [2, 1], "holding": 0, "count": 4, "reached": 4}]
    assert goal["success"] == 0  # a 2-stack is not the 3-stack target's goal
    doc = json.loads(out.read_text())
    assert len(doc["records"]) == 12 and doc["summary"] == summary


def test_world_outcome_counts_single_pucks_as_stacks_of_one():
    state = WorldState.on_table(np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]]), np.full(3, 0.02))
    assert option_outcomes.world_outcome(state) == {"stack_heights": [1, 1, 1], "holding": 0}


def test_bad_episode_count_is_refused():
    with pytest.raises(ValueError, match="episodes must be >= 1, got 0"):
        option_outcomes.option_outcomes(None, [], None, episodes=0, seed=0)
