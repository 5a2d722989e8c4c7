"""Prioritized replay: sum tree, sampling statistics, importance weights, frame sharing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.replay import PrioritizedReplay, ReplayStateError, SumTree
from sim.heights import HeightmapRangeError, to_metres, to_millimetres

R = 8


def _frame(value: float) -> np.ndarray:
    """An R x R height map [m] whose top-left pixel encodes ``value`` (other pixels 0)."""
    h = np.zeros((R, R), np.float32)
    h[0, 0] = value
    return h


def _fill(buf: PrioritizedReplay, n: int) -> None:
    for i in range(n):
        buf.push(_frame(0.001 * (i % 200)), i % 2, i, float(i), _frame(0.001 * ((i + 1) % 200)),
                 (i + 1) % 2, False)


def test_quantize_round_trip_and_range() -> None:
    h = np.array([[0.0, 0.02], [0.04, 0.2549]], np.float32)
    q = to_millimetres(h)
    assert q.dtype == np.uint8 and q.tolist() == [[0, 20], [40, 255]]
    assert np.allclose(to_metres(q), h, atol=0.0005)
    assert to_millimetres(np.full((2, 2), -0.003, np.float32)).max() == 0  # noise below table
    with pytest.raises(HeightmapRangeError, match="0.3000 m"):
        to_millimetres(np.full((2, 2), 0.3, np.float32))
    with pytest.raises(HeightmapRangeError, match="NaN"):
        to_millimetres(np.full((2, 2), np.nan, np.float32))


def test_sum_tree_prefix_matches_cumsum() -> None:
    rng = np.random.default_rng(0)
    tree = SumTree(37)
    values = rng.random(37) * (rng.random(37) > 0.3)  # some empty leaves
    tree.set(np.arange(37), values)
    assert tree.root == pytest.approx(values.sum())
    mass = rng.random(5000) * values.sum()
    expected = np.searchsorted(np.cumsum(values), mass, side="right")
    found = tree.find_prefix(mass)
    assert np.all(values[found] > 0)
    assert np.mean(found == expected) > 0.999  # ties at exact boundaries only


def test_sampling_frequencies_follow_priorities() -> None:
    """Chi-square goodness of fit of sampled slots against p_i^alpha / sum p^alpha."""
    n = 8
    buf = PrioritizedReplay(n, R, alpha=0.6)
    _fill(buf, n)
    td = np.array([0.1, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 0.01])
    buf.update_priorities(np.arange(n), td)
    expected_p = (td + buf.priority_eps) ** 0.6
    expected_p /= expected_p.sum()
    assert np.allclose(buf.probabilities(), expected_p)
    rng = np.random.default_rng(1)
    draws = 40_000
    # batch size 1: independent draws, so the multinomial chi-square statistic applies exactly.
    counts = np.bincount(
        np.concatenate([buf.sample_indices(1, rng) for _ in range(draws)]), minlength=n
    )
    chi2 = float(((counts - draws * expected_p) ** 2 / (draws * expected_p)).sum())
    assert chi2 < 24.32  # 0.999 quantile of chi-square with 7 degrees of freedom
    # Stratified batches: same expectation, lower variance.
    batches = [buf.sample_indices(32, rng) for _ in range(draws // 32)]
    counts = np.bincount(np.concatenate(batches), minlength=n)
    chi2 = float(((counts - draws * expected_p) ** 2 / (draws * expected_p)).sum())
    assert chi2 < 24.32


def test_importance_weights_formula() -> None:
    n = 6
    buf = PrioritizedReplay(10, R, alpha=0.6)  # partly filled: N is the number stored
    _fill(buf, n)
    td = np.array([0.2, 1.0, 4.0, 0.05, 2.0, 3.0])
    buf.update_priorities(np.arange(n), td)
    p = (td + buf.priority_eps) ** 0.6
    p /= p.sum()
    beta = 0.4
    raw = (n * p) ** -beta
    expected = raw / raw.max()  # normalised by the largest weight in the buffer
    idx = np.array([0, 2, 3, 5, 2])
    assert np.allclose(buf.importance_weights(idx, beta), expected[idx], rtol=1e-6)
    batch = buf.sample(4, 1.0, np.random.default_rng(0))
    assert np.allclose(batch.weights, (1 / (n * p[batch.indices])) / (1 / (n * p.min())), rtol=1e-6)
    assert batch.weights.max() <= 1.0


def test_new_transitions_get_max_priority() -> None:
    buf = PrioritizedReplay(4, R, alpha=1.0, priority_eps=0.0)
    _fill(buf, 2)
    buf.update_priorities(np.array([0, 1]), np.array([3.0, 1.0]))
    _fill(buf, 1)
    assert np.allclose(buf.probabilities()[:3], np.array([3.0, 1.0, 3.0]) / 7.0)


def test_frames_shared_within_episode() -> None:
    buf = PrioritizedReplay(100, R)
    obs = [_frame(0.001 * k) for k in range(11)]
    for t in range(10):
        buf.push(obs[t], 0, t, 0.0, obs[t + 1], 1, t == 9)
    assert buf._frame_count == 11  # one frame per step plus the first observation
    out = buf.last_transitions(10)
    assert out["states"]["heightmap"].dtype == np.uint8
    assert [int(h[0, 0]) for h in out["states"]["heightmap"]] == list(range(10))
    assert [int(h[0, 0]) for h in out["next_states"]["heightmap"]] == list(range(1, 11))
    assert out["dones"].tolist() == [False] * 9 + [True]
    assert out["next_states"]["holding"].dtype == np.int8


@settings(max_examples=40, deadline=None)
@given(
    capacity=st.integers(1, 12),
    frames_per=st.sampled_from([1.0, 1.25, 2.0]),
    continues=st.lists(st.booleans(), min_size=1, max_size=60),
)
def test_buffer_matches_naive_fifo(capacity: int, frames_per: float, continues: list[bool]) -> None:
    """Whatever the episode structure, stored transitions are exactly the newest ones pushed."""
    buf = PrioritizedReplay(capacity, R, frames_per_transition=frames_per)
    naive: list[tuple[int, int, int]] = []
    obs = 0
    for t, cont in enumerate(continues):
        if not cont:
            obs = 100 + (t % 100)  # a fresh episode start (different frame)
        nxt = (obs + 7) % 250
        buf.push(_frame(obs / 1000), 0, t, 0.0, _frame(nxt / 1000), 0, False)
        naive.append((obs, t, nxt))
        obs = nxt
        assert 1 <= len(buf) <= capacity
        got = buf.last_transitions(len(buf))
        want = naive[-len(buf):]
        assert [int(h[0, 0]) for h in got["states"]["heightmap"]] == [w[0] for w in want]
        assert got["actions"].tolist() == [w[1] for w in want]
        assert [int(h[0, 0]) for h in got["next_states"]["heightmap"]] == [w[2] for w in want]
        assert np.count_nonzero(buf.probabilities()) == len(buf)
    if frames_per >= 2.0:
        assert len(buf) == min(capacity, len(continues))  # two frames each always fit


def test_state_dict_round_trip_and_mismatch() -> None:
    buf = PrioritizedReplay(16, R)
    _fill(buf, 20)
    buf.update_priorities(np.arange(5), np.arange(5) * 1.5)
    other = PrioritizedReplay(16, R)
    other.load_state_dict(buf.state_dict())
    a, b = buf.last_transitions(16), other.last_transitions(16)
    assert np.array_equal(a["states"]["heightmap"], b["states"]["heightmap"])
    assert np.array_equal(a["actions"], b["actions"])
    assert np.array_equal(buf._sum.tree, other._sum.tree)
    assert np.array_equal(buf._min.tree, other._min.tree)
    ra, rb = np.random.default_rng(3), np.random.default_rng(3)
    assert np.array_equal(buf.sample(8, 0.5, ra).indices, other.sample(8, 0.5, rb).indices)
    with pytest.raises(ReplayStateError, match="capacity mismatch"):
        PrioritizedReplay(8, R).load_state_dict(buf.state_dict())
    with pytest.raises(ReplayStateError, match="resolution mismatch"):
        PrioritizedReplay(16, R + 1).load_state_dict(buf.state_dict())


def test_bad_input_is_rejected() -> None:
    buf = PrioritizedReplay(4, R)
    with pytest.raises(ValueError, match="empty"):
        buf.sample(2, 0.4, np.random.default_rng(0))
    with pytest.raises(ValueError, match="shape"):
        buf.push(np.zeros((R + 1, R + 1)), 0, 0, 0.0, np.zeros((R + 1, R + 1)), 0, False)
    with pytest.raises(ValueError, match="holding"):
        buf.push(_frame(0), 2, 0, 0.0, _frame(0), 0, False)


def test_memory_budget_at_112_px() -> None:
    """100k transitions at 112 px: <= 13 KB per frame and < 3 GB allocated in total."""
    buf = PrioritizedReplay(100_000, 112)  # np.zeros is lazy, so this allocates no RAM
    assert buf._frames[0].nbytes <= 13 * 1024
    assert buf.memory_bytes() < 3e9
