"""Resumable fits of g: a fit interrupted at any save resumes to the uninterrupted fit's weights;
a fit found in the fit cache leaves what training would have."""

from __future__ import annotations

import pickle
from dataclasses import replace

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import abstraction.classifiers.training as training
from abstraction.classifiers import NearestNeighborClassifier
from abstraction.classifiers.drn import DRNClassifier
from abstraction.classifiers.cnn import CNNClassifier
from abstraction.classifiers.fit_checkpoint import (
    FinishedFit,
    FitCheckpointError,
    FitCheckpointing,
    fit_key,
    load_finished_fit,
    load_fit_progress,
    save_finished_fit,
    save_fit_progress,
)
from abstraction.classifiers.training import TrainConfig
from abstraction.opi import OPIConfig, online_partition_iteration
from tests.test_opi_checkpoint import planted_data

R = 12
STEPS = 12
CONFIG = TrainConfig.thesis_drn(STEPS, batch_size=8, eval_batch_states=4, precision="fp32", eval_every=4,
                                augment="d4")


class Interrupted(Exception):
    """Stands for the session ending in the middle of a fit."""


def pixel_pairs(seed: int = 0, states: int = 6, pairs: int = 60):
    rng = np.random.default_rng(seed)
    maps = (rng.random((states, R, R)) < 0.1).astype(np.float32) * 0.02
    s_idx = rng.integers(0, states, pairs)
    actions = rng.integers(0, R * R, pairs)
    labels = (actions % R >= R // 2).astype(np.int64) + 2 * (s_idx % 2)
    batch = {"heightmap": maps[s_idx], "holding": (s_idx % 2).astype(np.int64)}
    return batch, actions, labels


def fit(stem=None, interrupt_after: int | None = None, monkeypatch=None, cache=None) -> DRNClassifier:
    clf = DRNClassifier(R * R, CONFIG)
    states, actions, labels = pixel_pairs()
    if interrupt_after is not None:
        saves = []
        real_save = training.save_fit_progress

        def save_then_stop(*args, **kwargs):
            real_save(*args, **kwargs)
            saves.append(1)
            if len(saves) == interrupt_after:
                raise Interrupted

        monkeypatch.setattr(training, "save_fit_progress", save_then_stop)
    try:
        if stem is None:
            clf.fit(states, actions, labels, 4, seed=3)
        else:
            with clf.resumable_fits(stem, every_seconds=0.0, cache=cache):
                clf.fit(states, actions, labels, 4, seed=3)
    finally:
        if monkeypatch is not None:
            monkeypatch.undo()
    return clf


@settings(max_examples=6, deadline=None)
@given(interrupt_after=st.integers(1, STEPS - 1))
def test_a_fit_interrupted_at_any_save_resumes_to_the_uninterrupted_weights(tmp_path_factory, interrupt_after):
    expected = fit()
    stem = tmp_path_factory.mktemp("fit") / "opi.ckpt"
    with pytest.MonkeyPatch.context() as mp, pytest.raises(Interrupted):
        fit(stem, interrupt_after, mp)
    left = list(stem.parent.glob("opi.ckpt.fit-*"))
    assert len(left) == 1
    assert load_fit_progress(left[0], left[0].name.split("fit-")[1]).step == interrupt_after
    resumed = fit(stem)
    assert not list(stem.parent.glob("opi.ckpt.fit-*"))  # removed once the fit ends
    for name, tensor in expected.model.state_dict().items():
        torch.testing.assert_close(resumed.model.state_dict()[name], tensor, rtol=0, atol=0)
    assert resumed.train_report.history == expected.train_report.history
    assert resumed.train_report.best_step == expected.train_report.best_step
    assert resumed.temperature == expected.temperature


def test_the_fit_key_changes_with_every_input_the_result_depends_on():
    states, actions, labels = pixel_pairs()
    clf = DRNClassifier(R * R, CONFIG)
    torch.manual_seed(0)
    model = clf.build_model(R, 4)
    images = torch.as_tensor(states["heightmap"]).unsqueeze(1)
    holding = torch.as_tensor(states["holding"])
    s_idx = np.arange(len(actions))
    base = fit_key(model, images, holding, s_idx, actions, labels, CONFIG, 0)
    torch.manual_seed(1)
    other_init = clf.build_model(R, 4)
    variants = [
        fit_key(other_init, images, holding, s_idx, actions, labels, CONFIG, 0),
        fit_key(model, images, holding, s_idx, actions, (labels + 1) % 4, CONFIG, 0),
        fit_key(model, images, holding, s_idx, (actions + 1) % (R * R), labels, CONFIG, 0),
        fit_key(model, images, holding, s_idx, actions, labels, replace(CONFIG, steps=STEPS + 1), 0),
        fit_key(model, images, holding, s_idx, actions, labels, CONFIG, 1),
    ]
    # the pooled DRN has the same weights as the plain one, so its key must say so itself
    pooled = DRNClassifier(R * R, CONFIG, input_pool=2).build_model(R, 4)
    pooled.load_state_dict(model.state_dict())
    variants.append(fit_key(pooled, images, holding, s_idx, actions, labels, CONFIG, 0))
    assert base == fit_key(model, images, holding, s_idx, actions, labels, CONFIG, 0)
    assert len(set(variants) | {base}) == len(variants) + 1
    # the plain DRN keys as before the option existed, also when unpickled without the attribute
    del model.input_pool  # falls back to the class default, 1: no options
    assert model.fit_key_options() == {}
    assert base == fit_key(model, images, holding, s_idx, actions, labels, CONFIG, 0)


def test_a_progress_file_of_another_fit_or_not_one_at_all_is_refused(tmp_path):
    clf = fit()
    path = tmp_path / "x.fit-0123"
    save_fit_progress(path, "0123", training.FitProgress(
        step=1, model=clf.model.state_dict(), optimizer={}, scheduler={}, numpy_rng={},
        torch_rng=torch.get_rng_state(), order=np.arange(3), cursor=0, best_accuracy=-1.0,
        best_step=0, best_state=None))
    assert load_fit_progress(path, "0123").step == 1
    with pytest.raises(FitCheckpointError, match="holds the fit '0123', not 'abcd'"):
        load_fit_progress(path, "abcd")
    garbage = tmp_path / "y.fit-abcd"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(FitCheckpointError, match="y.fit-abcd"):
        load_fit_progress(garbage, "abcd")
    assert load_fit_progress(tmp_path / "missing", "abcd") is None
    with pytest.raises(training.ClassifierError, match="every_seconds"):
        FitCheckpointing(tmp_path, every_seconds=-1)


def test_a_pickled_classifier_does_not_carry_where_this_process_saves_fits(tmp_path):
    clf = fit()
    with clf.resumable_fits(tmp_path / "stem"):
        copy = pickle.loads(pickle.dumps(clf))
        assert clf.fit_progress is not None
    assert copy.fit_progress is None
    assert clf.fit_progress is None


class RecordingNearestNeighbor(NearestNeighborClassifier):
    """1-NN that records the stem OPI gives it and leaves a fit file behind, as an interrupted
    fit would (module level: OPI pickles g into its checkpoint)."""

    stems: list = []

    def resumable_fits(self, stem, every_seconds=60.0, cache=None):
        type(self).stems.append(stem)
        stem.with_name(f"{stem.name}.fit-stale").write_bytes(b"")
        return super().resumable_fits(stem, every_seconds, cache)


def test_opi_gives_g_its_checkpoint_as_the_stem_and_clears_leftover_fit_files(tmp_path):
    path = tmp_path / "opi.ckpt"
    data = planted_data(0)
    expected = online_partition_iteration(data, NearestNeighborClassifier(3), OPIConfig(max_blocks=10_000))
    RecordingNearestNeighbor.stems = []
    got = online_partition_iteration(data, RecordingNearestNeighbor(3), OPIConfig(max_blocks=10_000),
                                     checkpoint_path=path)
    assert RecordingNearestNeighbor.stems == [path]
    assert not list(tmp_path.iterdir())
    assert np.array_equal(got.sa_labels, expected.sa_labels)


def assert_same_fit(got, expected) -> None:
    for name, tensor in expected.model.state_dict().items():
        torch.testing.assert_close(got.model.state_dict()[name], tensor, rtol=0, atol=0)
    assert got.temperature == expected.temperature
    assert got.train_report.history == expected.train_report.history


def test_a_fit_from_the_cache_leaves_the_classifier_and_the_rng_as_training_does(tmp_path):
    expected = fit()
    rng_after_training = torch.get_rng_state()
    first = fit(tmp_path / "a.opi", cache=tmp_path / "fits")
    assert not first.train_report.reused
    assert len(list((tmp_path / "fits").iterdir())) == 1
    torch.manual_seed(12345)  # the process's RNG elsewhere: the reused fit must set it as training does
    again = fit(tmp_path / "b.opi", cache=tmp_path / "fits")
    assert again.train_report.reused
    assert torch.equal(torch.get_rng_state(), rng_after_training)
    assert_same_fit(first, expected)
    assert_same_fit(again, expected)
    assert not list(tmp_path.glob("*.fit-*"))  # no progress file is left either way


def test_a_finished_fit_of_another_key_or_not_one_at_all_is_refused(tmp_path):
    clf = fit()
    path = tmp_path / "0123.fit"
    save_finished_fit(path, "0123", FinishedFit(clf.model.state_dict(), torch.get_rng_state(), clf.train_report,
                                                np.zeros((0, 4), np.float32), np.zeros(0, np.int64)))
    assert load_finished_fit(path, "0123").report == clf.train_report
    with pytest.raises(FitCheckpointError, match="holds the fit '0123', not 'abcd'"):
        load_finished_fit(path, "abcd")
    (tmp_path / "abcd.fit").write_bytes(b"not a fit")
    with pytest.raises(FitCheckpointError, match="abcd.fit is not a readable finished-fit file"):
        load_finished_fit(tmp_path / "abcd.fit", "abcd")
    assert load_finished_fit(tmp_path / "missing.fit", "abcd") is None
    assert load_finished_fit(None, "abcd") is None


def _grid_opi(data, size_threshold, tmp_path=None, name="run", cache=None):
    from abstraction.classifiers.training import TrainConfig

    clf = CNNClassifier(4, TrainConfig(steps=12, batch_size=16, eval_every=4, precision="fp32"))
    config = OPIConfig(max_blocks=6, size_threshold=size_threshold, confidence_threshold=0.0, seed=1)
    path = None if tmp_path is None else tmp_path / f"{name}.opi"
    return online_partition_iteration(data, clf, config, checkpoint_path=path, fit_cache=cache)


def test_opi_runs_sharing_a_fit_cache_train_each_fit_once_and_end_as_without_it(tmp_path):
    """A run repeating another's fits takes them all from the cache; a run at another threshold
    takes the fits the two share (at least the first, on the reward partition) and trains the
    rest; each ends where it ends without a cache."""
    import gymnasium

    import envs  # noqa: F401
    from experiments.pipeline import random_transitions

    env = gymnasium.make("pucks/GridStack-v0", grid_size=2, num_pucks=2)
    data = random_transitions(env, 240, seed=0)
    env.close()
    cache = tmp_path / "fits"
    first = _grid_opi(data, 40, tmp_path, "first", cache)
    assert first.fits >= 2 and first.reused_fits == 0
    again = _grid_opi(data, 40, tmp_path, "again", cache)
    assert again.fits == again.reused_fits == first.fits
    assert np.array_equal(again.sa_labels, first.sa_labels)
    for name, tensor in first.classifier.model.state_dict().items():
        torch.testing.assert_close(again.classifier.model.state_dict()[name], tensor, rtol=0, atol=0)
    other = _grid_opi(data, 5, tmp_path, "other", cache)  # splits further: new fits after the shared ones
    alone = _grid_opi(data, 5)
    assert 1 <= other.reused_fits < other.fits
    assert np.array_equal(other.sa_labels, alone.sa_labels)
    assert other.num_sa_blocks == alone.num_sa_blocks and other.stop_reason == alone.stop_reason
