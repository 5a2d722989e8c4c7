"""Quotient MDP construction, value iteration and the ground-MDP policy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from abstraction.classifiers import NearestNeighborClassifier
from abstraction.exact import figure_2_1_mdp, minimize
from abstraction.opi import online_partition_iteration
from abstraction.quotient import QuotientError, QuotientMDP, QuotientPolicy, finite_q_values
from abstraction.transitions import Transitions


def chain_quotient() -> QuotientMDP:
    # abstract states: 0 = {b0, b1}, 1 = {b2}, 2 = terminal; b0 stays, b1 -> 1, b2 -> terminal
    membership = np.array([[1, 1, 0], [0, 0, 1], [0, 0, 0]], dtype=bool)
    return QuotientMDP(membership, np.array([False, False, True]), np.array([0, 1, 2]),
                       np.array([0.0, 0.0, 10.0]))


def test_value_iteration_on_a_chain() -> None:
    vals = chain_quotient().value_iteration(0.5)
    np.testing.assert_allclose(vals.block_q, [2.5, 5.0, 10.0])
    np.testing.assert_allclose(vals.state_values, [5.0, 10.0, 0.0])
    # a custom reward (as options use): reward 1 for entering abstract state 1
    reach = chain_quotient().value_iteration(0.9, block_reward=np.array([0.0, 1.0, 0.0]))
    assert reach.block_q[1] == pytest.approx(1.0) and reach.block_q[0] == pytest.approx(0.9)


def test_majority_vote_picks_the_most_common_next_state() -> None:
    q = QuotientMDP.from_labels(
        sa_labels=np.array([0, 0, 0, 1]), num_blocks=2, rewards=np.array([1.0, 1.0, 1.0, 0.0]),
        next_state_blocks=np.array([1, 0, 1, -1]), membership=np.array([[1, 0], [0, 1]], bool),
        terminal=np.array([False, False]),
    )
    assert q.block_next.tolist() == [1, -1]  # block 1 has no reliable outcome
    assert q.block_reward.tolist() == [1.0, 0.0]


def test_policy_takes_best_block_and_samples_by_confidence() -> None:
    q = chain_quotient()
    policy = QuotientPolicy(q, q.value_iteration(0.5))
    proba = np.zeros((1, 4, 3))
    proba[0, 0] = [1.0, 0, 0]  # b0 (Q 2.5)
    proba[0, 1] = [0, 0.9, 0.1]  # b1 (Q 5), confident
    proba[0, 2] = [0, 0.3, 0.7]  # b2 (Q 10) but only 0.7 sure
    proba[0, 3] = [0, 0.6, 0.4]  # b1, less confident
    rng = np.random.default_rng(0)
    acts = np.concatenate([policy.act(proba, rng) for _ in range(200)])
    assert set(acts.tolist()) == {2}  # highest-Q block wins
    strict = QuotientPolicy(q, q.value_iteration(0.5), confidence_threshold=0.8)
    acts = np.concatenate([strict.act(proba, rng) for _ in range(2000)])
    assert set(acts.tolist()) == {1}  # b2 prediction filtered; b1 via the 0.9-sure action only
    loose = QuotientPolicy(q, q.value_iteration(0.5), confidence_threshold=0.5)
    masked = loose.act(np.repeat(proba, 3000, axis=0), rng, action_mask=np.array([[1, 1, 0, 1]] * 3000, bool))
    frac = np.mean(masked == 1)
    assert set(masked.tolist()) == {1, 3} and 0.55 < frac < 0.65  # 0.9 : 0.6 in proportion
    none = strict.act(np.full((500, 4, 3), 1 / 3), rng)  # nothing confident: random action
    assert set(none.tolist()) == {0, 1, 2, 3}


def test_acting_by_the_original_rule_keeps_t_c_for_projection_and_drops_it_for_the_block() -> None:
    """Under an ``ours`` partition, ``acting_confidence_rule="original"`` lets the best block compete
    where g is only 0.7 sure of it, while the state's block set (its projection) keeps T_c."""
    q = chain_quotient()
    values = q.value_iteration(0.5)
    proba = np.zeros((1, 4, 3))
    proba[0, 0] = [1.0, 0, 0]  # b0
    proba[0, 1] = [0, 0.9, 0.1]  # b1, confident
    proba[0, 2] = [0, 0.3, 0.7]  # b2, the best block, below T_c
    proba[0, 3] = [0, 0.6, 0.4]  # b1
    rng = np.random.default_rng(0)
    gated = QuotientPolicy(q, values, confidence_threshold=0.8)
    ungated = QuotientPolicy(q, values, confidence_threshold=0.8, acting_confidence_rule="original")
    assert set(np.concatenate([gated.act(proba, rng) for _ in range(300)]).tolist()) == {1}
    assert set(np.concatenate([ungated.act(proba, rng) for _ in range(300)]).tolist()) == {2}
    assert ungated.confidence_rule == "ours" and ungated.acting_confidence_rule == "original"
    assert gated.acting_confidence_rule == "ours"
    np.testing.assert_array_equal(ungated.abstract_states(proba), gated.abstract_states(proba))
    with pytest.raises(QuotientError, match="'loose'"):
        QuotientPolicy(q, values, acting_confidence_rule="loose")


def test_abstract_states_exact_and_nearest() -> None:
    q = chain_quotient()
    policy = QuotientPolicy(q, q.value_iteration(0.5))
    proba = np.zeros((3, 2, 3))
    proba[0, :, 0], proba[0, 1] = 1.0, [0, 1.0, 0]  # {b0, b1} -> state 0
    proba[1, :, 2] = 1.0  # {b2} -> state 1
    proba[2, 0, 1], proba[2, 1, 2] = 1.0, 1.0  # {b1, b2}: unseen, nearest (Jaccard) is state 0 or 1
    got = policy.abstract_states(proba)
    assert got[0] == 0 and got[1] == 1 and got[2] in (0, 1)


def test_opi_quotient_policy_is_optimal_in_figure_2_1_world() -> None:
    nxt, rew, _ = figure_2_1_mdp()
    s, a = np.nonzero(nxt >= 0)
    feats = np.eye(14, dtype=np.float32)
    data = Transitions(feats[s], a, rew[s, a], feats[nxt[s, a]], np.zeros(len(s), bool))
    out = online_partition_iteration(data, NearestNeighborClassifier(4))
    q = QuotientMDP.from_opi(out, data.rewards)
    vals = q.value_iteration(0.9)
    ground = finite_q_values(nxt, rew, 0.9)
    # lifted Q of every transition equals the ground optimum (Theorem 2 through OPI)
    np.testing.assert_allclose(vals.block_q[out.sa_labels], ground[s, a], atol=1e-6)
    policy = QuotientPolicy(q, vals)
    acts = policy.act(out.classifier.predict_proba(feats), np.random.default_rng(0))
    assert np.allclose(ground[np.arange(14), acts], ground.max(axis=1))
    assert minimize(nxt, rew).num_state_blocks == q.num_states == 3


def test_bad_quotient_inputs() -> None:
    with pytest.raises(QuotientError, match="block_next contains 7"):
        QuotientMDP(np.ones((2, 2), bool), np.zeros(2, bool), np.array([0, 7]), np.zeros(2))
    with pytest.raises(QuotientError, match="gamma"):
        chain_quotient().value_iteration(1.0)
    q = chain_quotient()
    with pytest.raises(QuotientError, match=r"\(N, A, 3\)"):
        QuotientPolicy(q, q.value_iteration(0.5)).act(np.zeros((1, 2, 5)), np.random.default_rng(0))


def test_the_quotient_agent_acts_by_the_partition_s_confidence_rule():
    """fit_partition hands OPI's T_c rule to the agent, whose policy then projects and acts by it."""
    from agents.quotient_agent import QuotientAgent

    membership = np.array([[True, False], [False, True]])
    quotient = QuotientMDP(membership, np.array([False, True]), block_next=np.array([1, 1]),
                           block_reward=np.array([0.0, 10.0]))
    values = quotient.value_iteration(0.9)
    agent = QuotientAgent(None, quotient, values, confidence_threshold=0.5, confidence_rule="original")
    assert agent.policy.confidence_rule == "original"
    assert QuotientAgent(None, quotient, values).policy.confidence_rule == "ours"


def test_acting_rules_pick_an_action_of_the_chosen_block():
    """proportional samples the block's pixels, most_confident takes the top one, region_centre the
    centre of the block's largest region, neighbour_agreement the pixel with the most agreeing
    neighbours and deepest the pixel farthest from the block's edge: never a stray pixel."""
    side = 8
    membership = np.array([[True, True], [False, False]])
    quotient = QuotientMDP(membership, np.array([False, True]), block_next=np.array([0, 1]),
                           block_reward=np.array([0.0, 10.0]))
    values = quotient.value_iteration(0.9)
    proba = np.zeros((1, side * side, 2))
    proba[..., 0] = 1.0
    blob = [r * side + c for r in range(4, 7) for c in range(4, 7)]  # a 3 x 3 region of block 1
    stray = 0 * side + 0  # one confident pixel elsewhere, the most confident of all
    proba[0, blob] = [0.05, 0.95]
    proba[0, stray] = [0.0, 1.0]
    rng = np.random.default_rng(0)
    for rule, expect in (("most_confident", {stray}), ("region_centre", {5 * side + 5}),
                         ("neighbour_agreement", {5 * side + 5}), ("deepest", {5 * side + 5})):
        policy = QuotientPolicy(quotient, values, acting_rule=rule)
        assert {int(policy.act(proba, rng)[0]) for _ in range(20)} == expect
    proportional = QuotientPolicy(quotient, values)
    assert {int(proportional.act(proba, rng)[0]) for _ in range(400)} == set(blob) | {stray}
    with pytest.raises(QuotientError, match="'vote'"):
        QuotientPolicy(quotient, values, acting_rule="vote")


def test_neighbour_agreement_samples_among_the_best_supported_pixels_by_confidence():
    """Two 3 x 3 blobs of the chosen block: both centres have 9 agreeing pixels in their 3 x 3
    window, so the rule draws between them in proportion to confidence, and never an edge pixel."""
    from abstraction.quotient import agreeing_pixel

    side = 12
    pixels = np.zeros((side, side), dtype=bool)
    pixels[1:4, 1:4] = True
    pixels[7:10, 7:10] = True
    confidence = np.where(pixels, 0.5, 0.0)
    confidence[2, 2], confidence[8, 8] = 0.9, 0.3
    rng = np.random.default_rng(0)
    draws = [agreeing_pixel(pixels, confidence, rng) for _ in range(400)]
    assert set(draws) == {2 * side + 2, 8 * side + 8}
    assert 0.65 < draws.count(2 * side + 2) / len(draws) < 0.85  # 0.9 / (0.9 + 0.3) = 0.75
    with pytest.raises(QuotientError, match="at least one pixel"):
        agreeing_pixel(np.zeros((side, side), dtype=bool), confidence, rng)


def test_deepest_pixel_takes_the_middle_of_a_ring_not_its_hole_or_edge():
    """A ring 3 px wide around a hole (a place beside a puck): region_centre's centroid is the
    hole, so it returns the ring's inner edge; deepest returns a pixel of the ring's middle circle,
    drawn among those in proportion to confidence."""
    from abstraction.quotient import deepest_pixel, region_centre

    side = 21
    rows, cols = np.mgrid[:side, :side]
    radius = np.hypot(rows - 10, cols - 10)
    ring = (radius >= 4) & (radius < 7)
    confidence = np.where(ring, 0.9, 0.0)
    rng = np.random.default_rng(0)
    draws = {deepest_pixel(ring, confidence, rng) for _ in range(200)}
    middle = {int(i) for i in np.flatnonzero(ring & (radius >= 4.9) & (radius < 6.1))}
    assert draws and draws <= middle
    centre = region_centre(ring)
    assert radius.ravel()[centre] < 4.5  # the inner edge, next to the hole
    with pytest.raises(QuotientError, match="at least one pixel"):
        deepest_pixel(np.zeros((side, side), dtype=bool), confidence, rng)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_deepest_pixel_is_a_block_pixel_at_the_largest_distance_to_the_outside(seed):
    from scipy import ndimage

    from abstraction.quotient import deepest_pixel

    rng = np.random.default_rng(seed)
    side = int(rng.integers(3, 16))
    pixels = rng.random((side, side)) < rng.uniform(0.1, 0.9)
    pixels[rng.integers(side), rng.integers(side)] = True
    confidence = rng.random((side, side))
    index = deepest_pixel(pixels, confidence, rng)
    depth = ndimage.distance_transform_edt(np.pad(pixels, 1))[1:-1, 1:-1]
    assert pixels.ravel()[index]
    assert depth.ravel()[index] == depth[pixels].max()
