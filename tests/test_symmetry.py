"""The table's D4 symmetry (sim.symmetry): the world rules, the goals and the height map commute
with it, which is what D4 augmentation of g's training data relies on; and the classifier's
augmented pair logits are those of the transformed image read back in the original frame."""

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings, strategies as st

from abstraction.classifiers.augment import transform_images
from abstraction.classifiers.training import pair_logits
from sim import rules, symmetry
from sim.heightmap import rasterize
from sim.tasks import Task, is_component, is_stack, is_stairs, sample_start
from sim.workspace import Workspace

WS = Workspace(resolution=56)


def test_group_laws() -> None:
    image = np.arange(5 * 5).reshape(5, 5)
    seen = {symmetry.transform_image(image, k).tobytes() for k in symmetry.D4}
    assert len(seen) == 8  # eight distinct images: the elements are distinct
    for k in symmetry.D4:
        back = symmetry.transform_image(symmetry.transform_image(image, k), symmetry.inverse(k))
        np.testing.assert_array_equal(back, image)
    with pytest.raises(Exception, match="0..7, got 8"):
        symmetry.inverse(8)


@pytest.mark.parametrize("k", symmetry.D4)
def test_pixel_map_is_the_image_map(k: int) -> None:
    """transform_action sends a pixel to where transform_image moves its value."""
    r = 6
    image = np.arange(r * r).reshape(r, r)
    moved = symmetry.transform_image(image, k).reshape(-1)
    actions = np.arange(r * r)
    np.testing.assert_array_equal(moved[symmetry.transform_action(actions, k, r)], actions)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10**6), st.integers(2, 4), st.sampled_from(symmetry.D4),
       st.lists(st.tuples(st.integers(0, 3), st.floats(-1, 1), st.floats(-1, 1)), min_size=1, max_size=12))
def test_rules_goals_and_height_map_commute_with_the_table_symmetry(seed, n, k, moves) -> None:
    rng = np.random.default_rng(seed)
    state = sample_start(rng, WS, n, (0.028, 0.044), Task("stack", n))
    image = symmetry.transform_state(state, k, WS)
    for puck, dx, dy in moves:
        i = puck % n
        x, y = state.positions[i] + np.array([dx, dy]) * 1.3 * state.radii[i]
        tx, ty = symmetry.transform_point(float(x), float(y), k, WS)
        state, ok = rules.apply(state, WS, float(x), float(y))
        image, tok = rules.apply(image, WS, tx, ty)
        assert ok == tok
        assert image.equals(symmetry.transform_state(state, k, WS), atol=1e-9)
        heights, _ = rasterize(state, WS)
        theights, _ = rasterize(image, WS)
        np.testing.assert_array_equal(theights, symmetry.transform_image(heights, k))
        assert is_stack(image, 2) == is_stack(state, 2) and is_stack(image, 3) == is_stack(state, 3)
        assert is_component(image, n) == is_component(state, n)
        assert is_stairs(image) == is_stairs(state)


class _PixelModel(torch.nn.Module):
    """Logits of a pixel from that pixel's value alone (and the hand): equivariant under D4."""

    def forward(self, images: torch.Tensor, holding: torch.Tensor) -> torch.Tensor:
        v = images.flatten(1)[:, :, None]  # (B, R*R, 1)
        return torch.cat([v, v * 2 + holding[:, None, None], -v], dim=2)


class _PositionalModel(torch.nn.Module):
    """Logits of a pixel from its value plus its index: no element but the identity keeps it."""

    def forward(self, images: torch.Tensor, holding: torch.Tensor) -> torch.Tensor:
        v = images.flatten(1) + torch.arange(images[0].numel())
        return v[:, :, None].expand(-1, -1, 2)


@pytest.mark.parametrize("k", symmetry.D4)
def test_augmented_pair_logits_read_back_in_the_original_frame(k: int) -> None:
    torch.manual_seed(k)
    images = torch.rand(4, 1, 8, 8)
    holding = torch.tensor([0, 1, 0, 1])
    states = torch.tensor([0, 1, 1, 3, 2])
    actions = torch.tensor([0, 9, 63, 17, 40])
    plain = pair_logits(_PixelModel(), images, holding, states, actions)
    torch.testing.assert_close(pair_logits(_PixelModel(), images, holding, states, actions, symmetry=k), plain)
    np.testing.assert_array_equal(transform_images(images, k).numpy(), symmetry.transform_image(images.numpy(), k))
    if k:  # the check can fail: a model that is not equivariant gives other logits
        other = pair_logits(_PositionalModel(), images, holding, states, actions, symmetry=k)
        assert not torch.allclose(other, pair_logits(_PositionalModel(), images, holding, states, actions))


def test_d4_augmented_training_learns_an_equivariant_rule() -> None:
    """g trained with ``augment="d4"`` on a rule the symmetry keeps (the block of a pixel: on a
    puck or not) still learns it; an unknown augmentation is refused by name."""
    from abstraction.classifiers.drn import DRN
    from abstraction.classifiers.training import TrainConfig, TrainingError, train_pairs

    rng = np.random.default_rng(0)
    r, n = 16, 40
    yy, xx = np.mgrid[0:r, 0:r]
    discs = np.zeros((n, 1, r, r), dtype=np.float32)
    for i in range(n):  # two discs of radius about 2.5 px a state
        for cy, cx in rng.integers(3, r - 3, size=(2, 2)):
            discs[i, 0][(yy - cy) ** 2 + (xx - cx) ** 2 <= 6] = 1.0
    images = torch.as_tensor(discs)
    holding = torch.zeros(n, dtype=torch.long)
    state_index = np.repeat(np.arange(n), 12)
    actions = rng.integers(0, r * r, size=len(state_index))
    labels = images.flatten(1).numpy()[state_index, actions].astype(np.int64)
    torch.manual_seed(0)
    model = DRN(2, channels=8)
    config = TrainConfig(steps=150, batch_size=32, learning_rate=3e-3, eval_every=50, augment="d4", device="cpu",
                         precision="fp32")
    report, z, y = train_pairs(model, images, holding, state_index, actions, labels, config, seed=0)
    assert report.best_balanced_accuracy >= 0.8, report.history
    with pytest.raises(TrainingError, match="augment must be one of .*got 'd8'"):
        TrainConfig(augment="d8")


def test_the_d4_voting_classifier_is_exactly_equivariant() -> None:
    """``drn_d4`` (D4-augmented training, prediction by the vote of the eight symmetric images):
    the probabilities of a transformed state are the transformed probabilities, for any weights;
    the plain DRN's are not."""
    from abstraction.classifiers.drn import DRNClassifier
    from abstraction.classifiers.training import TrainConfig

    rng = np.random.default_rng(1)
    r, n = 16, 6
    heights = (rng.random((n, r, r)) > 0.7).astype(np.float32) * 0.02  # metres
    states = {"heightmap": heights, "holding": np.array([0, 1, 0, 1, 0, 1])}
    actions = rng.integers(0, r * r, size=n)
    labels = np.array([0, 1, 2, 0, 1, 2])
    config = TrainConfig(steps=3, batch_size=4, eval_every=3, device="cpu", precision="fp32", calibrate=False)
    voting = DRNClassifier(r * r, config, channels=8, symmetric=True)
    plain = DRNClassifier(r * r, config, channels=8)
    assert voting.config.augment == "d4" and plain.config.augment == "none"
    for clf, equivariant in ((voting, True), (plain, False)):
        clf.fit(states, actions, labels, 3, seed=0)
        p = clf.predict_proba(states).reshape(n, r, r, 3)
        errors = []
        for k in symmetry.D4[1:]:
            moved = {"heightmap": np.ascontiguousarray(symmetry.transform_image(heights, k)),
                     "holding": states["holding"]}
            q = clf.predict_proba(moved).reshape(n, r, r, 3)
            expected = np.moveaxis(symmetry.transform_image(np.moveaxis(p, -1, 1), k), 1, -1)
            errors.append(float(np.abs(q - expected).max()))
        assert (max(errors) < 1e-5) == equivariant, errors
