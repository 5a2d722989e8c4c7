"""Transitions container, .npz round trips, and partition label helpers."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from abstraction.partition import (
    LabelOutOfRangeError,
    block_sizes,
    canonicalize,
    check_labels,
    is_refinement,
    same_partition,
)
from abstraction.transitions import (
    DatasetFormatError,
    DatasetVersionError,
    LengthMismatchError,
    MetadataMismatchError,
    Transitions,
    TransitionsError,
)


def dict_transitions(n: int = 5, r: int = 4, seed: int = 0) -> Transitions:
    rng = np.random.default_rng(seed)
    states = {"heightmap": rng.integers(0, 60, (n, r, r)).astype(np.uint16),
              "holding": rng.integers(0, 2, n).astype(np.int8)}
    nxt = {"heightmap": rng.integers(0, 60, (n, r, r)).astype(np.uint16),
           "holding": rng.integers(0, 2, n).astype(np.int8)}
    return Transitions(states, rng.integers(0, r * r, n), rng.random(n), nxt, rng.random(n) < 0.3,
                       {"task": "stack", "resolution": r})


def assert_same(a: Transitions, b: Transitions) -> None:
    for x, y in ((a.states, b.states), (a.next_states, b.next_states)):
        if isinstance(x, dict):
            assert set(x) == set(y)
            for k in x:
                assert x[k].dtype == y[k].dtype and np.array_equal(x[k], y[k])
        else:
            assert x.dtype == y.dtype and np.array_equal(x, y)
    assert np.array_equal(a.actions, b.actions) and np.array_equal(a.rewards, b.rewards)
    assert np.array_equal(a.dones, b.dones) and a.metadata == b.metadata


def test_dict_states_round_trip_keeps_dtypes_and_metadata(tmp_path) -> None:
    t = dict_transitions()
    path = t.save(tmp_path / "data.npz")
    back = Transitions.load(path, expect_metadata={"task": "stack", "resolution": 4})
    assert_same(t, back)
    assert back.states["heightmap"].dtype == np.uint16


@settings(max_examples=20, deadline=None)
@given(n=st.integers(0, 20), dim=st.integers(1, 3), seed=st.integers(0, 1000))
def test_array_states_round_trip(tmp_path_factory, n, dim, seed) -> None:
    rng = np.random.default_rng(seed)
    t = Transitions(rng.random((n, dim)).astype(np.float32), rng.integers(0, 5, n), rng.random(n),
                    rng.random((n, dim)).astype(np.float32), rng.random(n) < 0.5, {"seed": seed})
    path = t.save(tmp_path_factory.mktemp("rt") / "t.npz")
    assert_same(t, Transitions.load(path))
    assert len(t) == n


def test_subset_and_concatenate() -> None:
    t = dict_transitions(6)
    joined = Transitions.concatenate([t.subset(slice(0, 2)), t.subset(slice(2, 6))])
    assert_same(t, joined)
    assert len(t.subset(np.array([True, False, True, False, False, False]))) == 2


def test_mismatched_lengths_name_every_array() -> None:
    with pytest.raises(LengthMismatchError, match=r"'rewards': 2"):
        Transitions(np.zeros((3, 1)), np.zeros(3, int), np.zeros(2), np.zeros((3, 1)), np.zeros(3))
    with pytest.raises(LengthMismatchError, match="holding"):
        Transitions({"heightmap": np.zeros((3, 2, 2)), "holding": np.zeros(2)}, np.zeros(3, int),
                    np.zeros(3), np.zeros((3, 1)), np.zeros(3))
    with pytest.raises(TransitionsError, match="integer"):
        Transitions(np.zeros((1, 1)), np.array([0.5]), np.zeros(1), np.zeros((1, 1)), np.zeros(1))
    with pytest.raises(TransitionsError, match="-3"):
        Transitions(np.zeros((1, 1)), np.array([-3]), np.zeros(1), np.zeros((1, 1)), np.zeros(1))


def test_corrupt_file_is_rejected(tmp_path) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"this is not a zip archive")
    with pytest.raises(DatasetFormatError, match="bad.npz"):
        Transitions.load(bad)
    path = dict_transitions().save(tmp_path / "ok.npz")
    truncated = tmp_path / "trunc.npz"
    truncated.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(DatasetFormatError, match="trunc.npz"):
        Transitions.load(truncated)
    with pytest.raises(FileNotFoundError, match="missing.npz"):
        Transitions.load(tmp_path / "missing.npz")


def test_wrong_version_and_missing_arrays_are_rejected(tmp_path) -> None:
    path = dict_transitions().save(tmp_path / "ok.npz")
    with np.load(path) as d:
        arrays = {k: d[k] for k in d.files}
    arrays["__format__"] = np.array(99)
    np.savez(tmp_path / "v99.npz", **arrays)
    with pytest.raises(DatasetVersionError, match="version 99"):
        Transitions.load(tmp_path / "v99.npz")
    arrays["__format__"] = np.array(1)
    del arrays["rewards"]
    np.savez(tmp_path / "norew.npz", **arrays)
    with pytest.raises(DatasetFormatError, match="'rewards'"):
        Transitions.load(tmp_path / "norew.npz")
    np.savez(tmp_path / "foreign.npz", x=np.zeros(3))
    with pytest.raises(DatasetFormatError, match="__format__"):
        Transitions.load(tmp_path / "foreign.npz")


def test_metadata_mismatch_names_key_and_values(tmp_path) -> None:
    path = dict_transitions().save(tmp_path / "d.npz")
    with pytest.raises(MetadataMismatchError, match=r"resolution=4, expected resolution=112"):
        Transitions.load(path, expect_metadata={"resolution": 112})
    with pytest.raises(MetadataMismatchError, match="'num_pucks'"):
        Transitions.load(path, expect_metadata={"num_pucks": 3})
    with zipfile.ZipFile(path) as z:
        meta = json.loads(np.load(path)["__metadata__"].item())
    assert meta == {"resolution": 4, "task": "stack"} and "__metadata__.npy" in z.namelist()


def test_label_helpers() -> None:
    assert same_partition(np.array([5, 5, 2, -1]), np.array([0, 0, 1, -1]))
    assert not same_partition(np.array([0, 0, 1]), np.array([0, 1, 1]))
    assert not same_partition(np.array([0, -1]), np.array([0, 0]))
    labels, k = canonicalize(np.array([[7, 3], [-1, 7]]))
    assert k == 2 and labels.tolist() == [[0, 1], [-1, 0]]
    assert is_refinement(np.array([0, 1, 2, 2]), np.array([0, 0, 1, 1]))
    assert not is_refinement(np.array([0, 0, 1]), np.array([0, 1, 1]))
    assert block_sizes(np.array([0, 2, 2, -1]), 3).tolist() == [1, 0, 2]
    with pytest.raises(LabelOutOfRangeError, match="label 3 at flat index 1"):
        check_labels(np.array([0, 3]), 3)
    with pytest.raises(LabelOutOfRangeError, match="label -1"):
        check_labels(np.array([-1]), 2)
    assert check_labels(np.array([-1, 1]), 2, allow_missing=True).tolist() == [-1, 1]
