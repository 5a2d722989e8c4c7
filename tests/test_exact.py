"""Exact minimisation: thesis Figure 2.1, agreement with the reference loop, Theorem 2."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from abstraction.exact import (
    MDPSpecError,
    bisimulation,
    figure_2_1_mdp as two_puck_world,
    minimize,
    minimize_reference,
    planted_symmetry_mdp as planted_mdp,
)
from abstraction.partition import is_refinement, same_partition
from abstraction.quotient import QuotientMDP, finite_q_values


def test_figure_2_1_bisimulation_has_14_blocks_homomorphism_3() -> None:
    nxt, rew, states = two_puck_world()
    assert len(np.unique(bisimulation(nxt, rew))) == 14
    res = minimize(nxt, rew)
    assert res.num_state_blocks == 3
    kinds = [s[0] for s in states]
    assert same_partition(res.state_blocks, np.unique(kinds, return_inverse=True)[1])
    # pick-the-stack, no-op-in-stack (both reward 10) are different blocks; total blocks small
    assert res.num_sa_blocks < 10
    assert np.all(res.sa_blocks >= 0)


def test_reference_agrees_on_figure_2_1() -> None:
    nxt, rew, _ = two_puck_world()
    a, b = minimize(nxt, rew), minimize_reference(nxt, rew)
    assert np.array_equal(a.sa_blocks, b.sa_blocks)
    assert np.array_equal(a.state_blocks, b.state_blocks)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    base=st.integers(1, 8),
    actions=st.integers(1, 4),
    copies=st.integers(1, 3),
    inadmissible=st.floats(0.0, 0.4),
    terminal_frac=st.floats(0.0, 0.3),
)
def test_vectorised_matches_reference(seed, base, actions, copies, inadmissible, terminal_frac) -> None:
    rng = np.random.default_rng(seed)
    nxt, rew, term = planted_mdp(rng, base, actions, copies, terminal_frac=terminal_frac)
    nxt = np.where(rng.random(nxt.shape) < inadmissible, -1, nxt)
    a, b = minimize(nxt, rew, term), minimize_reference(nxt, rew, term)
    assert np.array_equal(a.sa_blocks, b.sa_blocks)
    assert np.array_equal(a.state_blocks, b.state_blocks)
    assert a.num_sa_blocks == b.num_sa_blocks and a.num_state_blocks == b.num_state_blocks
    # inadmissible and terminal pairs are unlabelled; everything else is labelled
    assert np.array_equal(a.sa_blocks >= 0, (nxt >= 0) & ~term[:, None])


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), base=st.integers(1, 6), actions=st.integers(1, 4),
       copies=st.integers(1, 3))
def test_result_is_reward_respecting_ssp_and_coarser_than_bisimulation(seed, base, actions, copies) -> None:
    rng = np.random.default_rng(seed)
    nxt, rew, term = planted_mdp(rng, base, actions, copies, terminal_frac=0.2)
    res = minimize(nxt, rew, term)
    adm = res.sa_blocks >= 0
    lab = res.sa_blocks[adm]
    for b in np.unique(lab):
        members = lab == b
        assert len(np.unique(rew[adm][members])) == 1  # reward respecting
        assert len(np.unique(res.state_blocks[nxt[adm][members]])) == 1  # SSP (deterministic)
    # every homomorphism state partition is coarser than bisimulation
    assert is_refinement(bisimulation(nxt, rew, term), res.state_blocks)
    # the planted copies of one base state always end up in one state block
    copies_of = np.arange(len(nxt)) // copies
    assert is_refinement(copies_of, res.state_blocks)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), base=st.integers(1, 7), actions=st.integers(1, 4),
       copies=st.integers(1, 3), gamma=st.floats(0.0, 0.95))
def test_theorem_2_lifted_q_equals_ground_q(seed, base, actions, copies, gamma) -> None:
    rng = np.random.default_rng(seed)
    nxt, rew, term = planted_mdp(rng, base, actions, copies, num_rewards=3, terminal_frac=0.2)
    nxt = np.where(rng.random(nxt.shape) < 0.15, -1, nxt)
    res = minimize(nxt, rew, term)
    quotient = QuotientMDP.from_minimization(nxt, rew, res, term)
    values = quotient.value_iteration(gamma)
    ground = finite_q_values(nxt, rew, gamma, term)
    adm = res.sa_blocks >= 0
    lifted = values.block_q[res.sa_blocks[adm]]
    np.testing.assert_allclose(lifted, ground[adm], rtol=1e-7, atol=1e-7)
    assert np.all(np.isnan(ground[~adm]))


def test_terminal_states_form_one_absorbing_class() -> None:
    # 0 -> 1 (terminal) and 2 -> 3 (terminal): terminals merge, their own actions are ignored
    nxt = np.array([[1], [0], [3], [2]])
    rew = np.array([[1.0], [5.0], [1.0], [7.0]])
    term = np.array([False, True, False, True])
    res = minimize(nxt, rew, term)
    assert res.num_state_blocks == 2
    assert res.state_blocks[1] == res.state_blocks[3] != res.state_blocks[0]
    assert res.sa_blocks[1, 0] == -1 and res.sa_blocks[0, 0] == res.sa_blocks[2, 0]
    # a non-terminal dead end (no admissible action) is not merged with terminals
    dead = minimize(np.array([[1], [-1], [-1]]), np.zeros((3, 1)), np.array([False, False, True]))
    assert dead.state_blocks[1] != dead.state_blocks[2]


@pytest.mark.parametrize(
    "nxt, rew, term, match",
    [
        (np.array([0, 1]), np.zeros(2), None, "2-D"),
        (np.array([[0.0, 1.0]]), np.zeros((1, 2)), None, "integer"),
        (np.array([[0, 1]]), np.zeros((2, 2)), None, "reward shape"),
        (np.array([[0, 5]]), np.zeros((1, 2)), None, r"next_state\[0, 1\] = 5"),
        (np.array([[0, -2]]), np.zeros((1, 2)), None, r"next_state\[0, 1\] = -2"),
        (np.array([[0]]), np.array([[np.nan]]), None, r"reward\[0, 0\] = nan"),
        (np.array([[0]]), np.zeros((1, 1)), np.array([True, False]), "terminal must have shape"),
        (np.array([[0]]), np.zeros((1, 1)), np.array([1]), "bool"),
    ],
)
def test_bad_mdp_arrays_are_rejected(nxt, rew, term, match) -> None:
    with pytest.raises(MDPSpecError, match=match):
        minimize(nxt, rew, term)
    with pytest.raises(MDPSpecError, match=match):
        bisimulation(nxt, rew, term)
