"""Neural classifiers g: the training helpers, the grid-world CNN and the pixel DRN."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch
from torch.nn import functional as F
from hypothesis import given, settings
from hypothesis import strategies as st

import envs  # noqa: F401  (registers the gymnasium ids)
from abstraction.classifiers.base import ClassifierError, NotFittedError, StateActionClassifier
from abstraction.classifiers.cnn import CNNClassifier
from abstraction.classifiers.drn import (DRN, MAX_CHANNELS, DRNClassifier, SceneAttention, SceneRelations,
                                         fold_batch_norms)
from abstraction.classifiers.registry import make_classifier
from abstraction.classifiers.training import (
    TrainConfig,
    TrainingError,
    balanced_accuracy,
    deduplicate_states,
    oversample_indices,
    stratified_holdout,
)


def env_states(env_id: str, n: int, seed: int = 0, **kwargs) -> dict[str, np.ndarray]:
    """``n`` start states of an env (holding alternates 0/1 so both heads are exercised)."""
    env = gymnasium.make(env_id, **kwargs)
    maps = [env.reset(seed=seed + i)[0]["heightmap"] for i in range(n)]
    env.close()
    return {"heightmap": np.stack(maps), "holding": np.arange(n) % 2}


def take(states: dict[str, np.ndarray], idx) -> dict[str, np.ndarray]:
    return {k: v[idx] for k, v in states.items()}


FAST = TrainConfig(steps=3, batch_size=8, eval_every=3, eval_batch_states=8)


# ---------------------------------------------------------------------- training helpers
@settings(max_examples=50, deadline=None)
@given(counts=st.lists(st.integers(1, 40), min_size=1, max_size=6), seed=st.integers(0, 2**31 - 1))
def test_oversampling_equalises_class_counts_exactly(counts: list[int], seed: int) -> None:
    labels = np.repeat(np.arange(len(counts)) * 3, counts)  # non-contiguous class ids
    np.random.default_rng(seed).shuffle(labels)
    idx = oversample_indices(labels, np.random.default_rng(seed))
    classes, got = np.unique(labels[idx], return_counts=True)
    assert np.array_equal(classes, np.unique(labels))
    assert np.all(got == max(counts))
    assert set(idx.tolist()) == set(range(len(labels)))  # every original example is kept


def test_stratified_holdout_takes_a_fifth_of_each_class_and_never_a_whole_class() -> None:
    labels = np.repeat([0, 1, 2, 3], [100, 10, 2, 1])
    train, held = stratified_holdout(labels, 0.2, np.random.default_rng(0))
    assert np.intersect1d(train, held).size == 0
    assert np.array_equal(np.sort(np.concatenate([train, held])), np.arange(len(labels)))
    assert np.bincount(labels[held], minlength=4).tolist() == [20, 2, 1, 0]
    assert set(labels[train].tolist()) == {0, 1, 2, 3}


def test_balanced_accuracy_weights_classes_equally() -> None:
    y = np.array([0] * 98 + [1, 1])
    assert balanced_accuracy(y, np.zeros(100, dtype=int)) == pytest.approx(0.5)
    assert balanced_accuracy(y, y) == 1.0


def test_deduplicate_states_groups_identical_states() -> None:
    h = np.zeros((5, 4, 4), np.float32)
    h[1, 0, 0] = h[3, 0, 0] = 0.02
    first, inv = deduplicate_states(h, np.array([0, 0, 1, 0, 0]))
    assert len(first) == 3  # empty/0, bump/0, empty/1
    assert inv[0] == inv[4] and inv[1] == inv[3] and len({inv[0], inv[1], inv[2]}) == 3


def test_config_validation_and_thesis_presets() -> None:
    with pytest.raises(TrainingError, match="'rmsprop'"):
        TrainConfig(optimizer="rmsprop")
    with pytest.raises(TrainingError, match="1.5"):
        TrainConfig(holdout_fraction=1.5)
    drn = TrainConfig.thesis_drn()
    assert (drn.steps, drn.batch_size, drn.learning_rate, drn.lr_milestones, drn.optimizer) == (
        1500, 64, 0.1, (500, 1000), "sgd")
    assert drn.momentum == 0.9 and drn.weight_decay == 1e-4
    assert DRNClassifier(64, thesis_scale=True).config == drn
    short = TrainConfig.thesis_drn(300)  # the schedule keeps its shape at a reduced scale
    assert (short.steps, short.lr_milestones, short.learning_rate, short.batch_size) == (300, (100, 200), 0.1, 64)
    with pytest.raises(TrainingError, match="2"):
        TrainConfig.thesis_drn(2)
    longer_first_stage = TrainConfig.thesis_drn(1500, lr_drops=(2 / 3, 5 / 6))
    assert longer_first_stage.lr_milestones == (1000, 1250)
    assert TrainConfig.thesis_drn(1500, lr_drops=(1 / 3, 2 / 3)) == drn  # the thesis's thirds, spelt out
    for bad in [(0.8, 0.5), (0.0, 0.5), (0.5, 1.0), (0.5, 0.5), ()]:
        with pytest.raises(TrainingError, match="lr_drops"):
            TrainConfig.thesis_drn(1500, lr_drops=bad)
    with pytest.raises(TrainingError, match=r"\(1, 1\)"):  # two drops on one step of a 3-step run
        TrainConfig.thesis_drn(3, lr_drops=(0.3, 0.4))
    cnn = TrainConfig.thesis_cnn()
    assert (cnn.learning_rate, cnn.batch_size, cnn.weight_decay, cnn.patience) == (1e-3, 32, 1e-4, 1000)


# ---------------------------------------------------------------------- CNN (grid world)
@pytest.fixture(scope="module")
def grid_states() -> dict[str, np.ndarray]:
    return env_states("pucks/GridStack-v0", 60, grid_size=2, num_pucks=2)


def occupied_cells(heightmaps: np.ndarray, c: int) -> np.ndarray:
    """(N, C*C) whether a cell's centre pixel is on a puck."""
    r = heightmaps.shape[1]
    centres = ((np.arange(c) + 0.5) * (r // c)).astype(int)
    return (heightmaps[:, centres][:, :, centres] > 0).reshape(len(heightmaps), c * c)


def test_cnn_predict_proba_shape_and_errors(grid_states) -> None:
    clf = CNNClassifier(4, FAST)
    with pytest.raises(NotFittedError):
        clf.predict_proba(take(grid_states, slice(0, 2)))
    n = 12
    actions = np.arange(n) % 4
    clf.fit(take(grid_states, slice(0, n)), actions, np.arange(n) % 3, 3)
    p = clf.predict_proba(take(grid_states, slice(0, 5)))
    assert p.shape == (5, 4, 3) and p.dtype == np.float32
    assert np.all(p >= 0) and np.allclose(p.sum(-1), 1.0, atol=1e-5)
    # compact uint16 millimetres give the same scores as float metres
    mm = {"heightmap": np.round(grid_states["heightmap"][:5] * 1000).astype(np.uint16),
          "holding": grid_states["holding"][:5]}
    assert np.allclose(clf.predict_proba(mm), p, atol=1e-4)
    with pytest.raises(ClassifierError, match="num_actions = C\\*C"):
        CNNClassifier(5)
    with pytest.raises(ClassifierError, match="'heightmap' and 'holding'"):
        clf.predict_proba(grid_states["heightmap"][:2])
    with pytest.raises(ClassifierError, match="divisible by 8"):
        clf.predict_proba({"heightmap": np.zeros((1, 60, 60), np.float32), "holding": np.zeros(1)})


def test_cnn_fit_is_reproducible_under_a_seed(grid_states) -> None:
    s, a, y = take(grid_states, slice(0, 16)), np.arange(16) % 4, np.arange(16) % 2
    probs = []
    for _ in range(2):
        clf = CNNClassifier(4, FAST)
        clf.fit(s, a, y, 2, seed=7)
        probs.append(clf.predict_proba(s))
    assert np.array_equal(probs[0], probs[1])


def test_cnn_learns_occupancy_and_hand_state_blocks(grid_states) -> None:
    """Block = 2 * holding + (cell occupied): the blocks of grid-world stacking, roughly."""
    h, hold = grid_states["heightmap"], grid_states["holding"]
    occ = occupied_cells(h, 2)
    train, test = np.arange(40), np.arange(40, 60)
    s_idx = np.repeat(train, 4)
    a = np.tile(np.arange(4), len(train))
    y = 2 * hold[s_idx] + occ[s_idx, a]
    clf = CNNClassifier(4, TrainConfig(steps=150, batch_size=32, eval_every=50))
    clf.fit(take(grid_states, s_idx), a, y, 4, seed=0)
    assert clf.train_report is not None and clf.train_report.num_heldout > 0
    assert clf.train_report.best_balanced_accuracy == max(acc for _, acc, _ in clf.train_report.history)
    pred = clf.predict_proba(take(grid_states, test)).argmax(-1)
    true = 2 * hold[test][:, None] + occ[test]
    assert balanced_accuracy(true.ravel(), pred.ravel()) >= 0.95


# ---------------------------------------------------------------------- DRN (pixel actions)
def test_drn_scores_all_112px_pixels_for_both_hand_states_in_one_forward_pass() -> None:
    states = env_states("pucks/Stack-v0", 6, num_pucks=3)
    r = 112
    # fp32: the test recomputes the head's output by hand and compares exactly
    clf = DRNClassifier(r * r, TrainConfig(steps=2, batch_size=4, eval_every=2, eval_batch_states=8,
                                           precision="fp32"))
    with pytest.raises(NotFittedError):
        clf.predict_proba(states)
    rng = np.random.default_rng(0)
    clf.fit(states, rng.integers(0, r * r, 6), np.array([0, 1, 2, 0, 1, 2]), 3)
    assert isinstance(clf.model, DRN)

    calls: list[int] = []
    head_out: list[torch.Tensor] = []
    clf.model.register_forward_hook(lambda m, inp, out: calls.append(inp[0].shape[0]))
    clf.model.head.register_forward_hook(lambda m, inp, out: head_out.append(out))
    same = {"heightmap": np.repeat(states["heightmap"][:1], 2, 0), "holding": np.array([0, 1])}
    p = clf.predict_proba(same)
    assert calls == [2]  # one forward pass for both states: 2 x 12,544 pairs scored
    assert p.shape == (2, r * r, 3) and np.allclose(p.sum(-1), 1.0, atol=1e-5)
    assert head_out[0].shape[1] == 2 * 3  # K logits per pixel for each hand state
    # the hand state selects its head: holding=1 uses channels K..2K of the same feature map
    for hand in (0, 1):
        z = head_out[0][hand : hand + 1, 3 * hand : 3 * hand + 3]
        up = torch.nn.functional.interpolate(z, size=(r, r), mode="bilinear", align_corners=False)
        expect = torch.softmax(up.flatten(2).transpose(1, 2) / clf.temperature, -1)[0].numpy()
        assert np.allclose(p[hand], expect, atol=1e-5)
    assert not np.allclose(p[0], p[1])
    with pytest.raises(ClassifierError, match="R\\*R = 12544"):
        clf.predict_proba({"heightmap": np.zeros((1, 56, 56), np.float32), "holding": np.zeros(1)})


def test_drn_architecture_is_capped_at_32_channels_and_downsamples_twice() -> None:
    net = DRN(4)
    widths = [m.out_channels for m in net.modules() if isinstance(m, torch.nn.Conv2d)]
    assert max(widths[:-1]) == MAX_CHANNELS and widths[-1] == 8
    strides = [m.stride[0] for m in net.modules() if isinstance(m, torch.nn.Conv2d) and m.stride[0] > 1
               and m.kernel_size[0] > 1]
    assert strides == [2, 2]
    assert any(m.dilation[0] == 4 for m in net.modules() if isinstance(m, torch.nn.Conv2d))
    spatial = [m for m in net.modules() if isinstance(m, torch.nn.Conv2d) and m.kernel_size[0] > 1]
    assert len(spatial) + 1 == 26  # + the 1x1 head: DRN-C-26's weight layers (skips aside)
    with pytest.raises(ClassifierError, match="64"):
        DRN(4, channels=64)


@pytest.mark.parametrize(("options", "message"), [
    ({"channels": 0}, "DRN channels must be in"),
    ({"channels": MAX_CHANNELS + 1}, f"got {MAX_CHANNELS + 1}"),
    ({"input_pool": 0}, "input_pool must be an integer >= 1, got 0"),
    ({"input_pool": 1.5}, "input_pool must be an integer >= 1, got 1.5"),
    ({"global_context": True, "scene_relations": True, "relation_pool": 0}, "relation_pool must be an integer >= 1"),
    ({"context_products": True}, "context_products needs global_context"),
    ({"scene_relations": True}, "scene_relations needs global_context"),
])
def test_the_drn_and_its_classifier_reject_the_same_bad_options(options: dict, message: str) -> None:
    with pytest.raises(ClassifierError, match=message):
        DRN(4, **options)
    with pytest.raises(ClassifierError, match=message):
        DRNClassifier(16 * 16, **options)


def test_drn_learns_pixel_on_puck_versus_table() -> None:
    """Label each pixel action 'on a puck' / 'table'; check all pixels of unseen states."""
    r = 56
    states = env_states("pucks/Stack-v0", 40, seed=100, num_pucks=3, resolution=r)
    flat = states["heightmap"].reshape(40, -1) > 0
    rng = np.random.default_rng(0)
    s_idx, acts, labels = [], [], []
    for i in range(30):  # 30 training states, 16 puck + 48 table pixels each
        on = rng.choice(np.flatnonzero(flat[i]), 16)
        off = rng.choice(np.flatnonzero(~flat[i]), 48)
        s_idx += [i] * 64
        acts += [*on, *off]
        labels += [1] * 16 + [0] * 48
    s_idx = np.array(s_idx)
    train = take(states, s_idx)
    train["heightmap"] = np.round(train["heightmap"] * 1000).astype(np.uint16)  # compact storage
    # 64 pairs per step share ~27 forward passes (pairs of one state share one)
    clf = DRNClassifier(r * r, TrainConfig(
        steps=80, batch_size=64, optimizer="sgd", learning_rate=0.05, momentum=0.9, eval_every=25,
        eval_batch_states=16))
    clf.fit(train, np.array(acts), np.array(labels), 2, seed=0)
    pred = clf.predict_proba(take(states, slice(30, 40))).argmax(-1)
    assert balanced_accuracy(flat[30:].astype(int).ravel(), pred.ravel()) >= 0.9


def test_drn_coord_channels_see_where_a_pixel_is() -> None:
    """On an empty table every pixel looks alike; with row / column channels the DRN labels the
    right half apart from the left (a goal that depends on where pucks are needs that)."""
    r = 16
    states = {"heightmap": np.zeros((4, r, r), np.float32), "holding": np.zeros(4, np.int64)}
    acts = np.tile(np.arange(r * r), 4)
    labels = (acts % r >= r // 2).astype(np.int64)
    s_idx = np.repeat(np.arange(4), r * r)
    config = TrainConfig(steps=60, batch_size=64, optimizer="adam", learning_rate=3e-3, eval_every=30,
                         eval_batch_states=4, precision="fp32", deduplicate=False, balance=False)
    clf = DRNClassifier(r * r, config, coord_channels=True)
    assert clf.build_model(r, 2).stem[0].in_channels == 3
    clf.fit(take(states, s_idx), acts, labels, 2, seed=0)
    pred = clf.predict_proba(take(states, [0]))[0].argmax(-1)
    assert (pred == labels[: r * r]).mean() >= 0.95


def _corner_puck_task(r: int, puck: int) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray,
                                                  np.ndarray, TrainConfig]:
    """Four R x R tables, a ``puck`` x ``puck`` puck top-left on the even ones and bottom-right on
    the odd ones; every pixel of a table is labelled by its corner: (states, actions, state index, labels)
    and a short fp32 training config."""
    maps = np.zeros((4, r, r), np.float32)
    maps[0, :puck, :puck] = maps[2, :puck, :puck] = 0.02
    maps[1, -puck:, -puck:] = maps[3, -puck:, -puck:] = 0.02
    s_idx = np.repeat(np.arange(4), r * r)
    config = TrainConfig(steps=60, batch_size=64, optimizer="adam", learning_rate=3e-3, eval_every=30,
                         eval_batch_states=4, precision="fp32", deduplicate=False, balance=False)
    states = {"heightmap": maps, "holding": np.zeros(4, np.int64)}
    return states, np.tile(np.arange(r * r), 4), s_idx, (s_idx % 2).astype(np.int64), config


def _learns_the_corner_label_and_folds(clf, states, acts, s_idx, labels) -> None:
    """Fit ``clf`` on :func:`_corner_puck_task`'s pairs: it must label >= 95% of both states' pixels
    by the corner of their puck, and its folded inference copy must compute the same logits."""
    clf.fit(take(states, s_idx), acts, labels, 2, seed=0)
    pred = clf.predict_proba(take(states, [0, 1])).argmax(-1)
    assert (pred[0] == 0).mean() >= 0.95 and (pred[1] == 1).mean() >= 0.95
    images = torch.from_numpy(states["heightmap"][:2, None])
    holding = torch.zeros(2, dtype=torch.long)
    with torch.no_grad():
        expected = clf.model.eval()(images, holding)
        torch.testing.assert_close(fold_batch_norms(clf.model)(images, holding), expected, atol=1e-4, rtol=1e-4)


def test_drn_global_context_labels_every_pixel_by_a_far_away_puck() -> None:
    """Beyond the thesis (kind ``drn_context``): every pixel's label is which corner holds the one
    puck, so a pixel must see the whole table; the folded inference copy is the same function."""
    r = 16
    states, acts, s_idx, labels, config = _corner_puck_task(r, 3)
    clf = make_classifier("drn_context", gymnasium.make("pucks/Stack-v0", resolution=r), config)
    assert clf.coord_channels and clf.global_context
    _learns_the_corner_label_and_folds(clf, states, acts, s_idx, labels)


def test_drn_context_products_feed_the_context_layers_and_learn() -> None:
    """Beyond the thesis (kind ``drn_context_product``): the context layers see each pixel's
    features, their scene mean and the product of the two (3 x 32 inputs), the network learns a
    layout-dependent label, and the folded inference copy is the same function; the products
    without the context layers are refused."""
    r = 16
    states, acts, s_idx, labels, config = _corner_puck_task(r, 3)
    clf = make_classifier("drn_context_product", gymnasium.make("pucks/Stack-v0", resolution=r), config)
    assert clf.context_products and clf.global_context and clf.coord_channels
    assert clf.build_model(r, 2).context[0][0].in_channels == 3 * 32
    _learns_the_corner_label_and_folds(clf, states, acts, s_idx, labels)
    with pytest.raises(ClassifierError, match="context_products needs global_context"):
        DRNClassifier(r * r, config, context_products=True)


def test_drn_scene_attention_lets_a_pixel_read_the_whole_map_and_learns() -> None:
    """Beyond the thesis (kind ``drn_context_attention``): one self-attention block over the
    feature positions; a position's output depends on features far beyond the convolutions'
    receptive field, the network learns a layout-dependent label, and the folded inference copy
    (whose batch norms fold; the attention's layer norms stay) is the same function."""
    r = 16
    states, acts, s_idx, labels, config = _corner_puck_task(r, 3)
    clf = make_classifier("drn_context_attention", gymnasium.make("pucks/Stack-v0", resolution=r), config)
    assert clf.scene_attention and clf.global_context and clf.coord_channels
    block = SceneAttention(32)
    x = torch.randn(2, 32, 4, 4)
    y = x.clone()
    y[:, :, 3, 3] = torch.randn(2, 32)  # a change at one far corner moves the output at the other
    with torch.no_grad():
        assert not torch.allclose(block(x)[:, :, 0, 0], block(y)[:, :, 0, 0])
    _learns_the_corner_label_and_folds(clf, states, acts, s_idx, labels)
    with pytest.raises(ClassifierError, match="divisible by 4 heads"):
        SceneAttention(30)


def test_drn_scene_relations_hold_the_pair_a_position_is_not_in_and_learn() -> None:
    """Beyond the thesis (kind ``drn_context_relation``): the relation block's output at one
    position moves when a far cell changes, its scene half is one value at every position, the
    network learns a layout-dependent label, the folded inference copy is the same function, and
    the relations without the context layers are refused."""
    r = 16
    states, acts, s_idx, labels, config = _corner_puck_task(r, 3)
    clf = make_classifier("drn_context_relation", gymnasium.make("pucks/Stack-v0", resolution=r), config)
    assert clf.scene_relations and clf.global_context and clf.coord_channels
    assert clf.build_model(r, 2).context[0][0].in_channels == 2 * 32 + 2 * 32
    block = SceneRelations(8, hidden=4, pool=2)
    x = torch.randn(2, 8, 8, 8)
    y = x.clone()
    y[:, :, 6:, 6:] = torch.randn(2, 8, 2, 2)  # one far cell (of the 4 x 4 pooled ones) changes
    with torch.no_grad():
        out_x, out_y = block(x), block(y)
    assert out_x.shape == (2, 8, 8, 8)
    assert not torch.allclose(out_x[:, :, 0, 0], out_y[:, :, 0, 0])
    torch.testing.assert_close(out_x[:, :, 0, 0], out_x[:, :, 1, 1])  # one pooled cell, one value
    torch.testing.assert_close(out_x[:, 4:, 0, 0], out_x[:, 4:, 7, 7])  # the scene mean G
    _learns_the_corner_label_and_folds(clf, states, acts, s_idx, labels)
    fine = make_classifier("drn_context_relation_fine", gymnasium.make("pucks/Stack-v0", resolution=r), config)
    model = fine.build_model(r, 2)
    assert model.relations.pool == 1 and model.fit_key_options() == {"relation_pool": 1}
    assert clf.build_model(r, 2).fit_key_options() == {}  # the default pooling keeps earlier keys
    with pytest.raises(ClassifierError, match="scene_relations needs global_context"):
        DRNClassifier(r * r, config, scene_relations=True)
    with pytest.raises(ClassifierError, match="hidden >= 1 and pool >= 1"):
        SceneRelations(8, hidden=0)


def test_drn_input_pool_scores_every_pixel_from_a_pooled_map() -> None:
    """Beyond the thesis (kind ``drn_context_pool2``): the network sees the height map averaged
    over 2 x 2 pixels yet scores all R*R pixel actions, and still learns a layout-dependent label;
    the pooled map is all it sees (two maps with one pooled image get the same logits)."""
    r = 16
    states, acts, s_idx, labels, config = _corner_puck_task(r, 4)
    clf = make_classifier("drn_context_pool2", gymnasium.make("pucks/Stack-v0", resolution=r), config)
    assert clf.input_pool == 2 and clf.coord_channels and clf.global_context
    clf.fit(take(states, s_idx), acts, labels, 2, seed=0)
    proba = clf.predict_proba(take(states, [0, 1]))
    assert proba.shape == (2, r * r, 2)
    pred = proba.argmax(-1)
    assert (pred[0] == 0).mean() >= 0.95 and (pred[1] == 1).mean() >= 0.95
    same_pool = np.zeros((2, 1, r, r), np.float32)
    same_pool[0, 0, 0, 0] = 0.04  # one pixel of 0.04 and four of 0.01 average to the same 2 x 2 cell
    same_pool[1, 0, :2, :2] = 0.01
    with torch.no_grad():
        logits = clf.model.eval()(torch.from_numpy(same_pool), torch.zeros(2, dtype=torch.long))
    torch.testing.assert_close(logits[0], logits[1])
    with pytest.raises(ClassifierError, match="divisible by 8"):
        DRNClassifier(12 * 12, config, input_pool=2).check_resolution(12)
    with pytest.raises(ClassifierError, match="input_pool must be an integer >= 1"):
        DRNClassifier(r * r, config, input_pool=0)


def test_a_drn_pickled_before_its_options_existed_still_runs() -> None:
    """A cached partition's g, pickled by code without ``coord_channels`` / ``global_context``,
    unpickles without those attributes; the forward pass must not need them."""
    model = DRN(3).eval()
    images, holding = torch.rand(2, 1, 16, 16), torch.tensor([0, 1])
    with torch.no_grad():
        expected = model(images, holding)
        del model.coord_channels, model.global_context, model.input_pool  # as unpickled from the older code
        torch.testing.assert_close(model(images, holding), expected)


def test_a_pickled_drn_loads_on_this_machine_and_predicts_the_same() -> None:
    """A fit pickled elsewhere (a GPU machine: its ``device`` said cuda) takes this machine's device
    for ``device=None`` ("auto") and keeps its predictions; the folded copy the DRN predicts with
    is not pickled (it is remade from the model) and a pickle holds CPU tensors."""
    import pickle

    from abstraction.compute import resolve_device

    r = 16
    states = env_states("pucks/Stack-v0", 4, num_pucks=2, resolution=r)
    clf = DRNClassifier(r * r, TrainConfig(steps=2, batch_size=4, eval_every=2, eval_batch_states=8,
                                           precision="fp32"))
    clf.fit(states, np.array([0, 5, 9, 200]), np.array([0, 1, 0, 1]), 2)
    expected = clf.predict_proba(states)
    assert "_folded" in vars(clf)  # the prediction made the folded copy
    clf.device = torch.device("cuda")  # as the GPU machine that pickled it had it
    state = clf.__getstate__()
    assert "_folded" not in state
    assert all(t.device.type == "cpu" for t in state["model"].state_dict().values())
    loaded = pickle.loads(pickle.dumps(clf))
    assert loaded.device == resolve_device(None)
    assert all(t.device == loaded.device for t in loaded.model.state_dict().values())
    np.testing.assert_array_equal(loaded.predict_proba(states), expected)
    pinned = DRNClassifier(r * r, TrainConfig(steps=1, device="cpu"))
    assert pickle.loads(pickle.dumps(pinned)).device == torch.device("cpu")


def test_warm_start_refits_from_the_previous_weights_in_fewer_steps() -> None:
    """Beyond the thesis: OPI's next fit starts from the last one (a new head where the block count
    changed) and trains warm_steps steps."""
    r = 16
    states = {"heightmap": np.zeros((2, r, r), np.float32), "holding": np.zeros(2, np.int64)}
    acts = np.tile(np.arange(r * r), 2)
    s_idx = np.repeat(np.arange(2), r * r)
    config = TrainConfig.thesis_drn(30, batch_size=16, eval_batch_states=2, precision="fp32", warm_steps=6)
    assert config.warm().steps == 6 and config.warm().lr_milestones == (2, 4)
    clf = DRNClassifier(r * r, config)
    clf.fit(take(states, s_idx), acts, (acts % r >= r // 2).astype(np.int64), 2, seed=0)
    assert clf.train_report.steps_run == 30 and not hasattr(clf, "warm_tensors")
    trunk = clf.model.stem[0].weight.detach().clone()
    clf.fit(take(states, s_idx), acts, (acts % 3).astype(np.int64), 3, seed=0)
    assert clf.train_report.steps_run == 6
    total = len(clf.model.state_dict())
    assert clf.warm_tensors == total - 2  # all but the head's weight and bias (2K outputs now 6)
    fresh = DRNClassifier(r * r, config).build_model(r, 3)
    assert not torch.allclose(fresh.stem[0].weight, trunk)  # a fresh build would not start there
    with pytest.raises(TrainingError, match="warm_steps"):
        TrainConfig(warm_steps=0)


def test_an_ensemble_averages_its_members_probabilities_and_fits_each_from_its_own_seed():
    from abstraction.classifiers.ensemble import EnsembleClassifier
    from abstraction.classifiers.registry import classifier_kinds

    seeds: list[int] = []

    class Constant(StateActionClassifier):
        def __init__(self, value: float) -> None:
            super().__init__(3)
            self.value = value

        def _fit(self, states, actions, labels, num_classes, *, seed):
            seeds.append(seed)

        def _predict_proba(self, states):
            out = np.zeros((len(states), 3, 2), dtype=np.float32)
            out[..., 0], out[..., 1] = self.value, 1.0 - self.value
            return out

    ensemble = EnsembleClassifier([Constant(1.0), Constant(0.5), Constant(0.0)])
    states = np.zeros((4, 2), dtype=np.float32)
    ensemble.fit(states, np.zeros(4, dtype=np.int64), np.array([0, 1, 0, 1]), 2, seed=7)
    assert seeds == [7, 8, 9]
    np.testing.assert_allclose(ensemble.predict_proba(states), 0.5)
    assert "drn_ensemble3" in classifier_kinds()
    context3 = make_classifier("drn_context_ensemble3", gymnasium.make("pucks/Stack-v0", resolution=16))
    assert isinstance(context3, EnsembleClassifier) and len(context3.members) == 3
    assert all(m.coord_channels and m.global_context for m in context3.members)
    with pytest.raises(ClassifierError, match="at least one member"):
        EnsembleClassifier([])


def test_the_focal_loss_weighs_down_the_pairs_g_gets_right_and_keeps_old_keys() -> None:
    """Beyond the thesis (``TrainConfig.focal_gamma``): gamma 0 is plain cross entropy; gamma > 0
    weighs each pair by (1 - p_true)^gamma, so a confident right pair adds almost nothing and a
    wrong one nearly its whole cross entropy; the field at its default stays out of the config's
    values (the fingerprints of records made before it); a negative gamma is refused by name."""
    from abstraction.classifiers.training import pair_loss
    from sim.config_fields import config_values

    logits = torch.tensor([[4.0, 0.0], [0.0, 4.0]])
    labels = torch.tensor([0, 0])  # the first pair right and confident, the second wrong
    ce = F.cross_entropy(logits, labels, reduction="none")
    torch.testing.assert_close(pair_loss(logits, labels), ce.mean())
    focal = pair_loss(logits, labels, 2.0)
    p = torch.exp(-ce)
    torch.testing.assert_close(focal, ((1 - p) ** 2 * ce).mean())
    assert (1 - p[0]) ** 2 * ce[0] < 1e-3 * ce[0] and (1 - p[1]) ** 2 > 0.96
    assert "focal_gamma" not in config_values(TrainConfig()) and config_values(TrainConfig(focal_gamma=2.0))["focal_gamma"] == 2.0
    with pytest.raises(TrainingError, match="focal_gamma must be >= 0, got -1"):
        TrainConfig(focal_gamma=-1.0)


def test_drn_fine_head_draws_labels_per_pixel_where_the_thesis_head_cannot() -> None:
    """Beyond the thesis (kind ``drn_context_fine``): every pixel is labelled by whether its own
    pixel is occupied, on random pixel-sized noise. The thesis's head interpolates logits of
    4 x 4-pixel cells and cannot draw such a label; the fine head refines with level 1's
    full-resolution features and learns it, and its folded inference copy is the same function."""
    r = 16
    rng = np.random.default_rng(0)
    maps = (rng.random((4, r, r)) < 0.5).astype(np.float32) * 0.02
    states = {"heightmap": maps, "holding": np.zeros(4, np.int64)}
    s_idx = np.repeat(np.arange(4), r * r)
    acts = np.tile(np.arange(r * r), 4)
    labels = (maps.reshape(-1) > 0).astype(np.int64)
    config = TrainConfig(steps=80, batch_size=64, optimizer="adam", learning_rate=3e-3, eval_every=40,
                         eval_batch_states=4, precision="fp32", deduplicate=False, balance=False)
    env = gymnasium.make("pucks/Stack-v0", resolution=r)
    accuracy = {}
    for kind in ("drn_context", "drn_context_fine"):
        clf = make_classifier(kind, env, config)
        clf.fit(take(states, s_idx), acts, labels, 2, seed=0)
        pred = clf.predict_proba(take(states, [0, 1, 2, 3])).argmax(-1).reshape(-1)
        accuracy[kind] = float((pred == labels).mean())
    assert clf.fine_head and clf.build_model(r, 2).head.in_channels == 16
    assert accuracy["drn_context_fine"] >= 0.95 and accuracy["drn_context"] <= 0.8, accuracy
    images = torch.from_numpy(maps[:2, None])
    holding = torch.zeros(2, dtype=torch.long)
    with torch.no_grad():
        expected = clf.model.eval()(images, holding)
        torch.testing.assert_close(fold_batch_norms(clf.model)(images, holding), expected, atol=1e-4, rtol=1e-4)
