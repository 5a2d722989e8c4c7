"""Online Partition Iteration: Theorem 3 against the exact minimiser, thresholds, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from abstraction.classifiers import NearestNeighborClassifier, NotFittedError, TreeClassifier
from abstraction.exact import figure_2_1_mdp as two_puck_world
from abstraction.exact import minimize
from abstraction.exact import planted_symmetry_mdp as planted_mdp
from abstraction.opi import (
    OPIConfig,
    OPIError,
    block_sets,
    fit_on_rewards,
    online_partition_iteration,
    split_all,
    split_rewards,
)
from abstraction.partition import same_partition
from abstraction.transitions import Transitions


def covering_experience(rng, nxt, rew, term, max_repeats=2, one_hot=False):
    """Every admissible non-terminal (s, a) at least once, shuffled, states as features."""
    s, a = np.nonzero((nxt >= 0) & ~term[:, None])
    reps = rng.integers(1, max_repeats + 1, len(s))
    s, a = np.repeat(s, reps), np.repeat(a, reps)
    order = rng.permutation(len(s))
    s, a = s[order], a[order]
    ns = nxt[s, a]
    feat = np.eye(len(nxt), dtype=np.float32) if one_hot else np.arange(len(nxt), dtype=np.float32)[:, None]
    return Transitions(feat[s], a, rew[s, a], feat[ns], term[ns]), s, a, ns


def planted_experience(seed, base, actions, copies, terminal_frac, one_hot):
    """A planted-symmetry MDP (with a non-terminal state), its exact minimisation, its terminal
    states and :func:`covering_experience` of it."""
    rng = np.random.default_rng(seed)
    nxt, rew, term = planted_mdp(rng, base, actions, copies, num_rewards=2, terminal_frac=terminal_frac)
    if np.all(term):
        term[0] = False
    return minimize(nxt, rew, term), term, covering_experience(rng, nxt, rew, term, one_hot=one_hot)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), base=st.integers(1, 7), actions=st.integers(1, 4),
       copies=st.integers(1, 3), terminal_frac=st.floats(0.0, 0.3), one_hot=st.booleans())
def test_theorem_3_opi_with_1nn_equals_exact_minimisation(seed, base, actions, copies, terminal_frac, one_hot) -> None:
    exact, term, (data, s, a, ns) = planted_experience(seed, base, actions, copies, terminal_frac, one_hot)
    out = online_partition_iteration(data, NearestNeighborClassifier(actions), OPIConfig(max_blocks=10_000))
    assert out.stop_reason == "converged"
    assert out.num_sa_blocks == exact.num_sa_blocks
    assert same_partition(out.sa_labels, exact.sa_blocks[s, a])
    assert same_partition(out.next_state_blocks, exact.state_blocks[ns])
    assert np.array_equal(out.terminal[out.next_state_blocks], term[ns])


def test_opi_finds_three_state_blocks_in_figure_2_1_world() -> None:
    nxt, rew, _ = two_puck_world()
    term = np.zeros(len(nxt), dtype=bool)
    data, s, a, ns = covering_experience(np.random.default_rng(0), nxt, rew, term, one_hot=True)
    for clf in (NearestNeighborClassifier(4), TreeClassifier(4)):
        out = online_partition_iteration(data, clf)
        assert out.num_state_blocks == 3
        assert same_partition(out.sa_labels, minimize(nxt, rew).sa_blocks[s, a])


def test_split_rewards_groups_equal_rewards_up_to_rounding() -> None:
    labels, k = split_rewards(np.array([0.0, 1.0, 1.0 + 1e-9, -1.0, 0.0]))
    assert k == 3 and labels.tolist() == [1, 2, 2, 0, 1]
    _, k_exact = split_rewards(np.array([1.0, 1.0 + 1e-9]), decimals=None)
    assert k_exact == 2


def test_split_respects_size_threshold_and_keeps_ids_stable() -> None:
    labels = np.array([0, 0, 0, 0, 1, 1])
    state_blocks = np.array([0, 0, 1, 1, 0, 1])
    out, k, hit = split_all(labels, 2, state_blocks, 2, size_threshold=0, max_blocks=10)
    assert (k, hit) == (4, False)
    # the part leading into c = 0 gets new ids, the rest keeps the old id
    assert out.tolist() == [2, 2, 0, 0, 3, 1]
    out2, k2, _ = split_all(labels, 2, state_blocks, 2, size_threshold=1, max_blocks=10)
    assert k2 == 3 and out2.tolist() == [2, 2, 0, 0, 1, 1]  # block 1's parts have 1 sample each
    out3, k3, hit3 = split_all(labels, 2, state_blocks, 2, size_threshold=0, max_blocks=3)
    assert (k3, hit3) == (3, True)
    # unreliable next states (-1) are not counted and stay in the old block
    out4, k4, _ = split_all(np.array([0, 0, 0]), 1, np.array([0, -1, 0]), 1, 0, 10)
    assert k4 == 1 and out4.tolist() == [0, 0, 0]


def test_confidence_threshold_filters_predictions_not_whole_states() -> None:
    proba = np.zeros((2, 3, 2))
    proba[0, :, 0] = [0.9, 0.95, 0.55]  # action 2 weakly says block 0, strongly... block 1 0.45
    proba[0, :, 1] = 1 - proba[0, :, 0]
    proba[1, :, 1] = [0.6, 0.6, 0.6]
    proba[1, :, 0] = 0.4
    members, reliable = block_sets(proba, confidence_threshold=0.7)
    assert members[0].tolist() == [True, False] and reliable[0]
    assert not reliable[1]  # every prediction filtered: no usable key
    _, rel_pct = block_sets(proba, confidence_threshold=0.7, confidence_percentile=50)
    assert rel_pct.tolist() == [True, False]
    _, rel_strict = block_sets(proba, confidence_threshold=0.7, confidence_percentile=0)
    assert rel_strict.tolist() == [False, False]  # the 0th percentile is the minimum 0.55
    mask = np.array([[True, True, False], [True, True, True]])
    members_m, _ = block_sets(proba, mask, confidence_threshold=0.0)
    assert members_m[0].tolist() == [True, False]  # inadmissible action 2 ignored


def test_max_blocks_limit_stops_iteration() -> None:
    rng = np.random.default_rng(3)
    nxt, rew, term = planted_mdp(rng, 8, 3, 1, num_rewards=2)
    exact = minimize(nxt, rew, term)
    assert exact.num_sa_blocks > 4
    data, *_ = covering_experience(rng, nxt, rew, term)
    out = online_partition_iteration(data, NearestNeighborClassifier(3), OPIConfig(max_blocks=4))
    assert out.num_sa_blocks == 4 and out.stop_reason == "max_blocks"
    assert out.classifier.num_classes == 4  # g refitted on the final labels


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), t_a=st.integers(0, 3), max_blocks=st.integers(2, 12),
       tree=st.booleans())
def test_a_shared_reward_fit_gives_the_same_partition_as_fitting_first(seed, t_a, max_blocks, tree) -> None:
    import copy

    rng = np.random.default_rng(seed)
    nxt, rew, term = planted_mdp(rng, 5, 3, 2, num_rewards=2, terminal_frac=0.2)
    if np.all(term):
        term[0] = False
    data, *_ = covering_experience(rng, nxt, rew, term)
    make = (lambda: TreeClassifier(3)) if tree else (lambda: NearestNeighborClassifier(3))  # noqa: E731
    config = OPIConfig(size_threshold=t_a, max_blocks=max_blocks, seed=seed % 1000)
    shared = fit_on_rewards(data, make(), config)
    plain = online_partition_iteration(data, make(), config)
    continued = online_partition_iteration(data, copy.deepcopy(shared), config, fitted_on_rewards=True)
    assert np.array_equal(plain.sa_labels, continued.sa_labels)
    assert np.array_equal(plain.next_state_blocks, continued.next_state_blocks)
    assert (plain.iterations, plain.stop_reason) == (continued.iterations, continued.stop_reason)


def test_a_reward_fit_from_other_data_is_refused() -> None:
    data = Transitions(np.zeros((3, 1)), np.zeros(3, dtype=int), [0.0, 1.0, 0.0], np.zeros((3, 1)), np.zeros(3))
    other = Transitions(np.zeros((3, 1)), np.zeros(3, dtype=int), [0.0, 1.0, 2.0], np.zeros((3, 1)), np.zeros(3))
    fitted = fit_on_rewards(other, NearestNeighborClassifier(1))
    with pytest.raises(OPIError, match="3 classes but the transitions have 2"):
        online_partition_iteration(data, fitted, fitted_on_rewards=True)


def test_projection_batches_do_not_change_the_result() -> None:
    rng = np.random.default_rng(5)
    nxt, rew, term = planted_mdp(rng, 6, 3, 2, terminal_frac=0.2)
    data, *_ = covering_experience(rng, nxt, rew, term)
    a = online_partition_iteration(data, NearestNeighborClassifier(3), OPIConfig(batch_size=1))
    b = online_partition_iteration(data, NearestNeighborClassifier(3), OPIConfig(batch_size=4096))
    assert np.array_equal(a.sa_labels, b.sa_labels)


def test_bad_opi_inputs() -> None:
    data = Transitions(np.zeros((3, 1)), np.array([0, 1, 5]), np.zeros(3), np.zeros((3, 1)), np.zeros(3))
    with pytest.raises(OPIError, match="action 5"):
        online_partition_iteration(data, NearestNeighborClassifier(2))
    with pytest.raises(OPIError, match="size_threshold"):
        OPIConfig(size_threshold=-1)
    with pytest.raises(OPIError, match="confidence_threshold"):
        OPIConfig(confidence_threshold=1.5)
    with pytest.raises(OPIError, match="max_blocks"):
        OPIConfig(max_blocks=0)
    many = Transitions(np.zeros((3, 1)), np.zeros(3, dtype=int), [1.0, 2.0, 3.0], np.zeros((3, 1)), np.zeros(3))
    with pytest.raises(OPIError, match="3 distinct rewards"):
        online_partition_iteration(many, NearestNeighborClassifier(1), OPIConfig(max_blocks=2))


def test_classifiers_reject_bad_input_and_predict_before_fit() -> None:
    from abstraction.classifiers import ActionOutOfRangeError
    from abstraction.partition import LabelOutOfRangeError
    from abstraction.transitions import LengthMismatchError

    for clf in (NearestNeighborClassifier(2), TreeClassifier(2)):
        with pytest.raises(NotFittedError, match=type(clf).__name__):
            clf.predict_proba(np.zeros((1, 1)))
        with pytest.raises(ActionOutOfRangeError, match="action 2"):
            clf.fit(np.zeros((2, 1)), np.array([0, 2]), np.array([0, 0]), 1)
        with pytest.raises(LabelOutOfRangeError, match="label 3"):
            clf.fit(np.zeros((2, 1)), np.array([0, 1]), np.array([0, 3]), 2)
        with pytest.raises(LengthMismatchError):
            clf.fit(np.zeros((2, 1)), np.array([0]), np.array([0, 0]), 1)


def test_classifiers_accept_dict_states_and_return_normalised_probabilities() -> None:
    rng = np.random.default_rng(0)
    states = {"heightmap": rng.integers(0, 40, (50, 4, 4)).astype(np.uint16),
              "holding": rng.integers(0, 2, 50).astype(np.int8)}
    actions = rng.integers(0, 16, 50)
    labels = (states["holding"] + (actions % 2)).astype(int)  # 3 classes
    for clf in (NearestNeighborClassifier(16), TreeClassifier(16)):
        clf.fit(states, actions, labels, 4, seed=1)
        p = clf.predict_proba(states)
        assert p.shape == (50, 16, 4)
        np.testing.assert_allclose(p.sum(axis=-1), 1.0, atol=1e-6)
        assert np.array_equal(clf.predict(states, actions), labels)  # memorised training pairs
        seen = np.unique(actions)
        assert np.all(p[:, seen, 3] == 0)  # a class never seen gets no mass
    unseen = np.setdiff1d(np.arange(16), seen)
    if unseen.size:  # 1-NN has no evidence for an untried action: uniform
        p = NearestNeighborClassifier(16)
        p.fit(states, actions, labels, 4)
        np.testing.assert_allclose(p.predict_proba(states)[:, unseen], 0.25)


def naive_split(labels, k, state_blocks, m, t_a, max_blocks):
    """Algorithm 3's nested loop with Algorithm 5 spelled out, one block at a time."""
    labels = labels.copy()
    for c in range(m):
        for b in range(k):  # blocks created for this c are entirely in c: never split again
            members = np.flatnonzero(labels == b)
            inside = members[state_blocks[members] == c]
            outside = members[(state_blocks[members] != c) & (state_blocks[members] >= 0)]
            if len(inside) > t_a and len(outside) > t_a:
                if k >= max_blocks:
                    return labels, k, True
                labels[inside] = k
                k += 1
    return labels, k, False


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 60), k=st.integers(1, 5), m=st.integers(1, 5),
       t_a=st.integers(0, 3), max_blocks=st.integers(1, 30))
def test_vectorised_split_equals_nested_loop(seed, n, k, m, t_a, max_blocks) -> None:
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, k, n)
    state_blocks = rng.integers(-1, m, n)
    k0 = max(k, int(labels.max()) + 1)
    want = naive_split(labels, k0, state_blocks, m, t_a, max(max_blocks, k0))
    got = split_all(labels, k0, state_blocks, m, t_a, max(max_blocks, k0))
    assert np.array_equal(got[0], want[0]) and got[1:] == want[1:]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), area=st.integers(1, 6))
def test_robust_projection_drops_exactly_the_blocks_predicted_on_too_few_actions(seed, area) -> None:
    rng = np.random.default_rng(seed)
    proba = rng.dirichlet(np.ones(3), size=(4, 12))
    members, reliable = block_sets(proba, min_block_area=area)
    counts = np.stack([np.bincount(p, minlength=3) for p in proba.argmax(-1)])
    assert np.array_equal(members, counts >= area)
    assert np.array_equal(reliable, members.any(axis=1))
    if area == 1:
        assert np.array_equal(members, block_sets(proba)[0])  # the thesis's rule


def test_robust_projection_ignores_a_single_misclassified_pixel_when_acting() -> None:
    from abstraction.quotient import QuotientMDP, QuotientPolicy

    q = QuotientMDP(membership=np.array([[True, True], [False, False]]), terminal=np.array([False, True]),
                    block_next=np.array([0, 1]), block_reward=np.array([0.0, 10.0]))
    proba = np.zeros((1, 20, 2))
    proba[0, :, 0] = 1.0
    proba[0, 7] = [0.0, 1.0]  # one pixel says "this action reaches the goal"
    rng = np.random.default_rng(0)
    thesis = QuotientPolicy(q, q.value_iteration(0.9))
    robust = QuotientPolicy(q, q.value_iteration(0.9), min_block_area=3)
    assert thesis.act(proba, rng)[0] == 7
    assert robust.act(proba, rng)[0] != 7
    with pytest.raises(OPIError, match="min_block_area"):
        OPIConfig(min_block_area=0)
