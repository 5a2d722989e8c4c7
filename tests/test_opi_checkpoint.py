"""OPI's checkpoint: an interrupted run resumes to the uninterrupted result; wrong files are refused."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from abstraction.classifiers import NearestNeighborClassifier, TreeClassifier
from abstraction.classifiers.training import TrainReport
from abstraction.opi import OPIConfig, online_partition_iteration
from abstraction.opi_checkpoint import OPICheckpointError
from tests.test_opi import planted_experience


class Interrupted(Exception):
    """Stands for the session ending in the middle of a fit."""


class InterruptedNearestNeighbor(NearestNeighborClassifier):
    """1-NN whose fits raise :class:`Interrupted` once ``fits_left`` reaches 0 (a class attribute,
    so that the copy restored from a checkpoint does not carry the count)."""

    fits_left: int | None = None

    def _fit(self, *args, **kwargs) -> None:
        cls = type(self)
        if cls.fits_left is not None:
            if cls.fits_left == 0:
                raise Interrupted
            cls.fits_left -= 1
        super()._fit(*args, **kwargs)


def planted_data(seed: int):
    _, _, (data, *_) = planted_experience(seed, base=5, actions=3, copies=2, terminal_frac=0.2, one_hot=True)
    return data


def run(data, config, path=None, fits_left=None):
    InterruptedNearestNeighbor.fits_left = fits_left
    try:
        return online_partition_iteration(data, InterruptedNearestNeighbor(3), config, checkpoint_path=path)
    finally:
        InterruptedNearestNeighbor.fits_left = None


def count_fits(data, config) -> int:
    calls = []
    clf = NearestNeighborClassifier(3)
    original = clf._fit
    clf._fit = lambda *a, **k: (calls.append(1), original(*a, **k))[1]
    online_partition_iteration(data, clf, config)
    return len(calls)


def stopped_after_one_fit(tmp_path):
    """The transitions, config and checkpoint of a run that ended during its second fit."""
    transitions, config, path = planted_data(3), OPIConfig(max_blocks=10_000), tmp_path / "opi.ckpt"
    with pytest.raises(Interrupted):
        run(transitions, config, path, fits_left=1)
    return transitions, config, path


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), size_threshold=st.sampled_from([0, 1]), data=st.data())
def test_an_interrupted_opi_resumes_to_the_uninterrupted_result(tmp_path_factory, seed, size_threshold, data) -> None:
    transitions = planted_data(seed)
    config = OPIConfig(size_threshold=size_threshold, max_blocks=10_000)
    expected = online_partition_iteration(transitions, NearestNeighborClassifier(3), config)
    fits = count_fits(transitions, config)
    interrupt_at = data.draw(st.integers(1, max(1, fits - 1)), label="fits before the interruption")
    path = tmp_path_factory.mktemp("opi") / "opi.ckpt"
    if fits > 1:
        with pytest.raises(Interrupted):
            run(transitions, config, path, fits_left=interrupt_at)
        assert path.exists()
    resumed = run(transitions, config, path)
    assert not path.exists()
    assert resumed.num_sa_blocks == expected.num_sa_blocks
    assert np.array_equal(resumed.sa_labels, expected.sa_labels)
    assert np.array_equal(resumed.next_state_blocks, expected.next_state_blocks)
    assert np.array_equal(resumed.membership, expected.membership)
    assert (resumed.iterations, resumed.stop_reason) == (expected.iterations, expected.stop_reason)


def test_a_resumed_run_refits_nothing_it_had_finished(tmp_path) -> None:
    transitions = planted_data(3)
    config = OPIConfig(max_blocks=10_000)
    fits = count_fits(transitions, config)
    assert fits >= 3, "the planted MDP should take several iterations"
    path = tmp_path / "opi.ckpt"
    with pytest.raises(Interrupted):
        run(transitions, config, path, fits_left=fits - 1)
    # the last fit is all that is left: one more fit budget suffices to finish
    out = run(transitions, config, path, fits_left=1)
    assert out.stop_reason == "converged"


def test_checkpoint_of_another_config_is_refused_naming_the_field(tmp_path) -> None:
    transitions, config, path = stopped_after_one_fit(tmp_path)
    with pytest.raises(OPICheckpointError, match="size_threshold: 0 there, 4 here"):
        run(transitions, dataclasses.replace(config, size_threshold=4), path)
    assert path.exists(), "a refused checkpoint is left for the run it belongs to"


def test_checkpoint_of_other_transitions_or_classifier_is_refused(tmp_path) -> None:
    transitions, config, path = stopped_after_one_fit(tmp_path)
    other = dataclasses.replace(transitions, rewards=transitions.rewards[::-1].copy())
    with pytest.raises(OPICheckpointError, match="other transitions"):
        run(other, config, path)
    with pytest.raises(OPICheckpointError, match="InterruptedNearestNeighbor, not a TreeClassifier"):
        online_partition_iteration(transitions, TreeClassifier(3), config, checkpoint_path=path)


def test_a_file_that_is_not_a_checkpoint_is_refused(tmp_path) -> None:
    path = tmp_path / "opi.ckpt"
    path.write_bytes(b"not a pickle")
    with pytest.raises(OPICheckpointError, match="not a readable OPI checkpoint"):
        run(planted_data(0), OPIConfig(), path)


def test_a_checkpoint_of_another_version_is_refused_naming_both(tmp_path) -> None:
    import pickle

    transitions, config, path = stopped_after_one_fit(tmp_path)
    payload = pickle.loads(path.read_bytes())
    path.write_bytes(pickle.dumps({**payload, "version": 99}))
    with pytest.raises(OPICheckpointError, match="format version 99, this code reads version 1"):
        run(transitions, config, path)
    path.write_bytes(pickle.dumps({"format": "something else"}))
    with pytest.raises(OPICheckpointError, match="is not an OPI checkpoint"):
        run(transitions, config, path)


class ResumedFitNearestNeighbor(NearestNeighborClassifier):
    """1-NN whose every fit reports that it resumed from a progress file, 50 core-s / 70 s of it
    spent in earlier sessions (as a DRN fit cut short by a session's end does)."""

    def _fit(self, *args, **kwargs) -> None:
        super()._fit(*args, **kwargs)
        self.train_report = TrainReport(steps_run=1, best_step=1, best_balanced_accuracy=1.0, seconds=71.0,
                                        num_train=1, num_heldout=0, core_seconds=51.0, earlier_seconds=70.0,
                                        earlier_core_seconds=50.0)


def test_a_resumed_run_counts_what_its_earlier_sessions_spent(tmp_path) -> None:
    """The cost of a resumed OPI is the whole run's: the checkpoint's seconds, and the earlier part
    of any fit that itself resumed from its progress file."""
    transitions, config, path = stopped_after_one_fit(tmp_path)
    saved = pickle.loads(path.read_bytes())["state"]
    resumed = run(transitions, config, path)
    assert resumed.earlier_core_seconds == saved.core_seconds and resumed.earlier_wall_seconds == saved.wall_seconds
    assert online_partition_iteration(transitions, NearestNeighborClassifier(3), config).earlier_core_seconds == 0.0
    fits = count_fits(transitions, config)
    counted = online_partition_iteration(transitions, ResumedFitNearestNeighbor(3), config)
    assert counted.fits == fits
    assert (counted.earlier_core_seconds, counted.earlier_wall_seconds) == (50.0 * fits, 70.0 * fits)
