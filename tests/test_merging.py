"""Merging the blocks g cannot tell apart (beyond the thesis): the repair of duplicate blocks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from abstraction.classifiers import NearestNeighborClassifier, TreeClassifier
from abstraction.errors import AbstractionError
from abstraction.exact import minimize
from abstraction.exact import planted_symmetry_mdp as planted_mdp
from abstraction.merging import merge_confused_blocks, merge_map, pair_accuracy
from abstraction.opi import OPIConfig, OPIError, online_partition_iteration, split_rewards
from abstraction.partition import canonicalize, same_partition
from tests.test_opi import covering_experience, planted_experience


@settings(max_examples=50, deadline=None)
@given(labels=st.lists(st.integers(0, 6), min_size=1, max_size=40), seed=st.integers(0, 2**16))
def test_canonical_labels_are_the_same_for_renamed_partitions(labels, seed) -> None:
    labels = np.array(labels)
    renamed = np.random.default_rng(seed).permutation(7)[labels]
    canon, _ = canonicalize(labels)
    assert np.array_equal(canon, canonicalize(renamed)[0])
    assert same_partition(canon, labels)
    assert canon[0] == 0 and set(canon.tolist()) == set(range(len(set(labels.tolist()))))


def test_pair_accuracy_is_chance_for_a_coin_and_one_for_a_perfect_classifier() -> None:
    acc = pair_accuracy(np.array([[50, 50, 0], [50, 50, 0], [0, 0, 9]]))
    assert acc[0, 1] == pytest.approx(0.5) and acc[0, 2] == pytest.approx(1.0)
    # block 0's pairs are all predicted as block 2: nothing says how g tells 0 from 1
    assert np.isnan(pair_accuracy(np.array([[0, 0, 7], [0, 5, 0], [0, 0, 1]]))[0, 1])


def test_merge_map_merges_only_confused_blocks_of_the_same_reward() -> None:
    counts = np.array([[40, 35, 5, 0],
                       [30, 45, 5, 0],
                       [0, 0, 60, 40],   # 2 and 3 confused too, but of different rewards
                       [0, 0, 45, 55]])
    target = merge_map(counts, np.array([0, 0, 0, 1]))
    assert target.tolist() == [0, 0, 2, 3]
    assert merge_map(counts, np.array([0, 0, 0, 1]), max_pair_accuracy=0.5).tolist() == [0, 1, 2, 3]


def test_merge_map_chains_merges_to_the_smallest_id() -> None:
    # 0 ~ 2 and 2 ~ 3, 1 apart from all: one group {0, 2, 3}
    counts = np.array([[50, 0, 50, 0], [0, 90, 0, 0], [50, 0, 30, 20], [0, 0, 50, 50]])
    assert merge_map(counts, np.zeros(4, int)).tolist() == [0, 1, 0, 0]


def _duplicated(rng, labels, block):
    """``labels`` with ``block``'s transitions shared at random with a new block: the duplicate
    of identical world transitions that a noisy projection creates."""
    out = labels.copy()
    members = np.flatnonzero(labels == block)
    out[members[rng.random(len(members)) < 0.5]] = labels.max() + 1
    return out


@pytest.mark.parametrize("seed", range(4))
def test_a_duplicated_block_is_merged_back_and_genuine_blocks_are_kept(seed) -> None:
    rng = np.random.default_rng(seed)
    nxt, rew, term = planted_mdp(rng, 4, 3, 2, num_rewards=2, terminal_frac=0.0)
    exact = minimize(nxt, rew, term)
    data, s, a, _ = covering_experience(rng, nxt, rew, term, max_repeats=12)
    truth = exact.sa_blocks[s, a]
    truth = np.unique(truth, return_inverse=True)[1].ravel()
    sizes = np.bincount(truth)
    dup = _duplicated(rng, truth, int(sizes.argmax()))
    k = int(dup.max()) + 1
    clf = TreeClassifier(3)
    clf.fit(data.states, data.actions, dup, k, seed=seed)
    reward_labels, _ = split_rewards(data.rewards)
    merged, merged_k = merge_confused_blocks(clf, data.states, data.actions, dup, k, reward_labels, seed=seed)
    assert merged_k == k - 1
    assert same_partition(merged, truth)
    # g fitted on the true partition tells every block apart: nothing merges
    clf.fit(data.states, data.actions, truth, k - 1, seed=seed)
    kept, kept_k = merge_confused_blocks(clf, data.states, data.actions, truth, k - 1, reward_labels, seed=seed)
    assert kept_k == k - 1 and np.array_equal(kept, truth)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), base=st.integers(1, 6), actions=st.integers(1, 4),
       copies=st.integers(1, 3), terminal_frac=st.floats(0.0, 0.3))
def test_merging_leaves_the_exact_minimisation_of_a_perfect_g_alone(seed, base, actions, copies,
                                                                    terminal_frac) -> None:
    exact, _, (data, s, a, _) = planted_experience(seed, base, actions, copies, terminal_frac, one_hot=True)
    out = online_partition_iteration(data, NearestNeighborClassifier(actions),
                                     OPIConfig(max_blocks=10_000, merge_confused=True))
    assert out.stop_reason == "converged" and out.merges == 0
    assert same_partition(out.sa_labels, exact.sa_blocks[s, a])


def test_bad_merge_settings_and_labels_are_refused() -> None:
    with pytest.raises(OPIError, match="merge_below"):
        OPIConfig(merge_confused=True, merge_below=0.3)
    with pytest.raises(OPIError, match="merge_sample"):
        OPIConfig(merge_confused=True, merge_sample=0)
    clf = TreeClassifier(2)
    states = np.zeros((3, 1), np.float32)
    clf.fit(states, np.zeros(3, int), np.array([0, 2, 2]), 3, seed=0)
    with pytest.raises(AbstractionError, match="every block id"):
        merge_confused_blocks(clf, states, np.zeros(3, int), np.array([0, 2, 2]), 3, np.zeros(3, int))


def test_opi_config_fingerprint_is_unchanged_while_merging_is_off() -> None:
    from experiments.campaign import jsonable

    values = jsonable(OPIConfig())
    assert not any(name.startswith("merge") for name in values)
    assert jsonable(OPIConfig(merge_confused=True))["merge_confused"] is True
