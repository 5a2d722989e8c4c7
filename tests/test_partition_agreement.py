"""benchmarks.partition_agreement: the scores read a refinement as one, a merge as a mix, and an
exact g on the exact partition scores 1 end to end."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmarks.partition_agreement import main, trial_of
from experiments.agreement import AgreementError, label_states, score_scene, scores

labellings = st.lists(st.integers(0, 4), min_size=2, max_size=200).map(np.array)


@settings(max_examples=60, deadline=None)
@given(labellings, st.integers(1, 3), st.integers(0, 2**31 - 1))
def test_a_split_of_every_exact_block_is_a_refinement(exact: np.ndarray, parts: int, seed: int) -> None:
    learnt = exact * parts + np.random.default_rng(seed).integers(parts, size=exact.size)
    s = scores(exact, learnt)
    assert s["homogeneity"] == pytest.approx(1.0) and s["refinement_accuracy"] == pytest.approx(1.0)
    assert s["share_refinement_accuracy"] == pytest.approx(1.0)
    assert s["learnt_classes"] >= s["exact_classes"]


@settings(max_examples=60, deadline=None)
@given(labellings, st.permutations(range(5)))
def test_a_relabelling_agrees_in_full(exact: np.ndarray, perm: list[int]) -> None:
    s = scores(exact, np.asarray(perm)[exact])
    for name in ("homogeneity", "completeness", "v_measure", "refinement_accuracy", "share_refinement_accuracy"):
        assert s[name] == pytest.approx(1.0), name
    assert s["ari"] == pytest.approx(1.0) or s["exact_classes"] == 1


@settings(max_examples=60, deadline=None)
@given(labellings)
def test_merging_two_exact_blocks_is_a_mix(exact: np.ndarray) -> None:
    present = np.unique(exact)
    if len(present) < 2:
        exact = np.concatenate([exact, [int(present[0]) + 1]])
        present = np.unique(exact)
    a, b = present[:2]
    learnt = np.where(exact == b, a, exact)
    s = scores(exact, learnt)
    assert s["homogeneity"] < 1.0 and s["refinement_accuracy"] < 1.0 and s["share_refinement_accuracy"] < 1.0
    assert s["completeness"] == pytest.approx(1.0)  # a merge keeps each exact block whole
    held = dict(s["learnt_holds"][int(a)]["exact"])
    assert set(held) == {int(a), int(b)}


@pytest.mark.parametrize("false_items", [49, 51])
def test_the_share_mapping_keeps_a_small_block_that_shares_its_learnt_block(false_items: int) -> None:
    """A learnt goal block holding the whole small exact goal block (50 items) beside about as many
    items of a large one (1000): the count majority maps it to whichever side has one item more,
    and on the large side scores the goal block 0; the share mapping maps it to the goal block on
    both sides of the tie."""
    exact = np.array([0] * 1000 + [1] * 50)
    learnt = np.array([0] * (1000 - false_items) + [1] * false_items + [1] * 50)
    s = scores(exact, learnt)
    assert s["share_refinement_accuracy"] == pytest.approx(((1000 - false_items) / 1000 + 1) / 2)
    majority_loses_the_goal = false_items > 50
    assert s["mapped_back"][1] == (0.0 if majority_loses_the_goal else 1.0)
    assert s["refinement_accuracy"] < s["share_refinement_accuracy"] if majority_loses_the_goal else \
        s["refinement_accuracy"] == pytest.approx(s["share_refinement_accuracy"])


def test_bad_labellings_are_refused() -> None:
    with pytest.raises(AgreementError, match="shapes"):
        scores(np.array([0, 1]), np.array([0]))


def test_an_exact_g_on_the_exact_partition_agrees_end_to_end() -> None:
    """The exact component partition at 32 px, with g the oracle of its own labels: every known
    pixel's learnt block is its exact one, and merging two blocks in g shows up as a mix."""
    from benchmarks.g_accuracy import OracleClassifier
    from experiments.exact_reference import exact_reference, generate_states
    from envs.task_table import TaskSpec
    from sim.seeding import make_rng

    source = TaskSpec("component", num_pucks=3, resolution=32).make()
    target = TaskSpec("stack", num_pucks=3, resolution=32).make()
    reference = exact_reference(source, [target], states=60)
    records = generate_states(target, 12, make_rng(5), reference.desc.copy())
    k = reference.num_blocks
    exact_g, merged_g = OracleClassifier(32 * 32, k), OracleClassifier(32 * 32, k)
    for rec in records:
        labels = reference.label_map(rec.world)
        exact_g.register(rec.heightmap, rec.holding, labels)
        merged_g.register(rec.heightmap, rec.holding, np.where(labels == 1, 0, labels))
    good = label_states(exact_g, reference.quotient, reference,
                        records, confidence_threshold=0.5)
    assert good["pixel_exact"].size > 0 and (good["pixel_learnt"] == good["pixel_exact"]).all()
    scene = score_scene(good, len(records))
    assert scene["pixels"]["homogeneity"] == pytest.approx(1.0) and scene["pixels"]["completeness"] == pytest.approx(1.0)
    assert scene["below_threshold_share"] == 0.0
    assert scene["abstract_states"]["homogeneity"] == pytest.approx(1.0)
    bad = label_states(merged_g, reference.quotient, reference,
                       records, confidence_threshold=0.5)
    assert {0, 1} <= set(np.unique(bad["pixel_exact"]).tolist())  # both merged blocks are on these pixels
    assert score_scene(bad, len(records))["pixels"]["homogeneity"] < 1.0
    source.close()
    target.close()


def test_the_command_line_names_a_bad_row_and_a_bad_file(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit):
        main(["--row", "stack9-nowhere", "--partitions", str(tmp_path / "stack2_t0_abc.pkl")])
    assert "stack9-nowhere" in capsys.readouterr().err
    with pytest.raises(AgreementError, match="not_a_partition"):
        trial_of(tmp_path / "not_a_partition.pkl")
    assert trial_of(Path("sources/component3_t12_1acc6cf4f8dc.pkl")) == 12


def test_the_markdown_rows_name_each_trial_and_its_outcome() -> None:
    from benchmarks.partition_agreement import markdown_rows

    scene = score_scene({"pixel_exact": np.array([0, 0, 1, 1]), "pixel_learnt": np.array([0, 0, 1, 2]),
                         "below_threshold": np.zeros(4, bool), "state_exact": np.array([0, 1]),
                         "state_learnt": np.array([3, 3])}, 2)
    entry = {"trial": 2, "learnt": {"num_blocks": 3, "num_states": 1}, "source": scene, "target": scene}
    result = {"row": "stack2-stack3", "partitions": [{**entry, "outcome": {"steps_to_threshold": 17261}},
                                                     {**entry, "outcome": {"steps_to_threshold": None}},
                                                     {**entry, "outcome": None}]}
    rows = markdown_rows(result)
    assert rows[0].startswith("| stack2-stack3 | 2 | 3 / 1 | 1.000 | 1.000 |") and rows[0].endswith("| 17,261 |")
    assert rows[1].endswith("| never |") and rows[2].endswith("| not run |")
    assert "| 0.50 |" in rows[0]  # two exact states in one learnt one: half mapped back
