"""g read under its data's block frequencies (``prior_correction``, beyond the thesis)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from abstraction.classifiers import NearestNeighborClassifier, TreeClassifier
from abstraction.classifiers.base import ClassifierError, correct_for_prior, label_prior
from abstraction.exact import minimize
from abstraction.exact import planted_symmetry_mdp as planted_mdp
from abstraction.opi import OPIConfig, fit_on_rewards, online_partition_iteration
from abstraction.partition import same_partition
from tests.test_opi import covering_experience

positive = st.floats(1e-3, 1.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(proba=arrays(np.float64, (3, 4), elements=positive), prior=arrays(np.float64, 4, elements=positive))
def test_the_correction_multiplies_each_class_by_its_prior_and_renormalises(proba, prior) -> None:
    proba = proba / proba.sum(-1, keepdims=True)
    prior = prior / prior.sum()
    out = correct_for_prior(proba, prior)
    assert np.allclose(out.sum(-1), 1.0)
    # Ratios between classes move by exactly the ratio of their priors.
    assert np.allclose(out[:, 0] / out[:, 1], proba[:, 0] * prior[0] / (proba[:, 1] * prior[1]))
    assert np.allclose(correct_for_prior(proba, np.full(4, 0.25)), proba)


def test_a_rare_class_loses_the_ambiguous_pixels_and_keeps_the_clear_ones() -> None:
    proba = np.array([[0.5, 0.5], [0.01, 0.99]], np.float32)  # ambiguous, then clearly class 1
    out = correct_for_prior(proba, np.array([0.95, 0.05]))
    assert out.dtype == np.float32
    assert out[0].argmax() == 0 and out[1].argmax() == 1
    assert out[0, 1] == pytest.approx(0.05)


def test_a_fit_records_its_label_frequencies_and_predictions_follow_the_switch() -> None:
    x = np.arange(8, dtype=np.float32)[:, None]
    actions = np.zeros(8, dtype=np.int64)
    labels = np.array([0, 0, 0, 0, 0, 0, 1, 2])
    clf = TreeClassifier(1)
    clf.fit(x, actions, labels, 3)
    assert np.allclose(clf.class_prior, label_prior(labels, 3)) and np.allclose(clf.class_prior.sum(), 1.0)
    plain = clf.predict_proba(x)
    clf.prior_correction = True
    assert np.allclose(clf.predict_proba(x), correct_for_prior(plain, clf.class_prior))
    clf.class_prior = None  # a classifier pickled before priors were kept
    with pytest.raises(ClassifierError, match="prior_correction on but no class prior"):
        clf.predict_proba(x)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), one_hot=st.booleans())
def test_opi_with_the_correction_still_finds_the_exact_partition_with_an_exact_g(seed, one_hot) -> None:
    # 1-NN on covering experience predicts one-hot probabilities, which the prior leaves one-hot:
    # Theorem 3's result holds with the switch on, and g comes back with the switch set.
    rng = np.random.default_rng(seed)
    nxt, rew, term = planted_mdp(rng, 5, 3, 2, num_rewards=2, terminal_frac=0.2)
    if np.all(term):
        term[0] = False
    data, s, a, ns = covering_experience(rng, nxt, rew, term, one_hot=one_hot)
    exact = minimize(nxt, rew, term)
    out = online_partition_iteration(data, NearestNeighborClassifier(3),
                                     OPIConfig(max_blocks=10_000, prior_correction=True))
    assert out.classifier.prior_correction is True
    assert same_partition(out.sa_labels, exact.sa_blocks[s, a])
    assert same_partition(out.next_state_blocks, exact.state_blocks[ns])


def test_a_reward_fit_pickled_without_a_prior_gets_the_reward_labels_frequencies() -> None:
    rng = np.random.default_rng(3)
    nxt, rew, term = planted_mdp(rng, 5, 3, 2, num_rewards=2, terminal_frac=0.2)
    if np.all(term):
        term[0] = False
    data, *_ = covering_experience(rng, nxt, rew, term)
    shared = fit_on_rewards(data, NearestNeighborClassifier(3))
    old = copy.deepcopy(shared)
    old.class_prior = None
    config = OPIConfig(prior_correction=True)
    a = online_partition_iteration(data, copy.deepcopy(shared), config, fitted_on_rewards=True)
    b = online_partition_iteration(data, old, config, fitted_on_rewards=True)
    assert np.array_equal(a.sa_labels, b.sa_labels)
    off = online_partition_iteration(data, copy.deepcopy(shared), OPIConfig(), fitted_on_rewards=True)
    assert off.classifier.prior_correction is False
