"""Classifier g by name: a new g is one new module plus one :func:`register_classifier` line.

:func:`make_classifier` builds a :class:`StateActionClassifier` for an env from a registered
*kind*. The built-ins (bottom of this module):

* ``"cnn"``     -- :class:`~abstraction.classifiers.cnn.CNNClassifier`, grid-action pucks envs.
* ``"drn"``     -- :class:`~abstraction.classifiers.drn.DRNClassifier`, pixel-action pucks envs.
* ``"tree"``    -- :class:`~abstraction.classifiers.tree.TreeClassifier` (one-hot actions), any
  discrete-action env; scoring N states is ``N * num_actions`` rows, so pixel envs need small
  OPI batches.
* ``"nearest"`` -- :class:`~abstraction.classifiers.nearest.NearestNeighborClassifier` (1-NN),
  any discrete-action env.
* ``"auto"``    -- ``"cnn"`` for grid-action pucks envs, ``"drn"`` for pixel-action ones.

A factory is ``factory(env, train, precision) -> StateActionClassifier``. ``train`` (a
:class:`~abstraction.classifiers.training.TrainConfig` or None for the classifier's own
defaults) and ``precision`` (replaces ``train.precision`` when given) configure the torch
classifiers; the tree and 1-NN are not trained by gradient steps and ignore both.

This module sits in the ``abstraction`` layer: the env is passed in and only read
(``env.unwrapped``, ``env.action_space``); nothing here imports ``envs``. Torch classifiers are
imported when first built, so importing the registry never pulls in torch.
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

from abstraction.classifiers.base import ClassifierError, StateActionClassifier
from abstraction.classifiers.nearest import NearestNeighborClassifier
from abstraction.classifiers.tree import TreeClassifier

if TYPE_CHECKING:
    from abstraction.classifiers.training import TrainConfig

ClassifierFactory = Callable[[Any, "TrainConfig | None", "str | None"], StateActionClassifier]
"""``factory(env, train, precision)`` -> a fresh, unfitted classifier for ``env``."""

EnvPredicate = Callable[[Any], bool]
"""``applies(env)``: whether a kind can act as g for ``env``."""


ClassifierKindError = ClassifierError
"""A classifier kind that is not registered, cannot be registered, or does not fit the env: a
:class:`~abstraction.errors.AbstractionError` (the message names the kind and the known ones)."""

UnknownClassifierError = ClassifierError
""":func:`make_classifier` got a kind that is not registered (the same class)."""

ClassifierNotApplicableError = ClassifierError
"""A registered kind that cannot act as g for the given env, e.g. the CNN on pixel actions (the
same class)."""


@dataclass(frozen=True)
class ClassifierKind:
    """One registry entry."""

    name: str
    factory: ClassifierFactory
    applies: EnvPredicate | None = None
    """None: applies to every env."""
    description: str = ""
    """One line, shown when the kind does not apply."""


_REGISTRY: dict[str, ClassifierKind] = {}


# ---------------------------------------------------------------------------------- env facts
def num_actions(env: Any) -> int:
    """The size of ``env``'s discrete action space."""
    n = getattr(env.action_space, "n", None)
    if n is None:
        raise ClassifierKindError(
            f"classifiers g need a discrete action space, got {type(env.action_space).__name__}"
        )
    return int(n)


def is_pucks_env(env: Any) -> bool:
    """A puck-world env (it has a ``workspace`` and a ``grid_size``, None for pixel actions)."""
    u = env.unwrapped
    return hasattr(u, "workspace") and hasattr(u, "grid_size")


def has_grid_actions(env: Any) -> bool:
    """A puck-world env whose actions are the cells of a C x C grid."""
    return is_pucks_env(env) and env.unwrapped.grid_size is not None


def has_pixel_actions(env: Any) -> bool:
    """A puck-world env whose actions are the pixels of its height map."""
    return is_pucks_env(env) and env.unwrapped.grid_size is None


# ---------------------------------------------------------------------------------- the registry
def register_classifier(
    name: str,
    factory: ClassifierFactory | None = None,
    *,
    applies: EnvPredicate | None = None,
    description: str = "",
    replace: bool = False,
) -> Any:
    """Register ``factory`` as kind ``name``; without ``factory``, a decorator that does so.

    ``applies(env)`` (optional) says for which envs the kind can act as g; :func:`make_classifier`
    refuses the others with :class:`ClassifierNotApplicableError`. Registering a taken name raises
    :class:`ClassifierKindError` unless ``replace``. Returns ``factory`` (or the decorator).
    """
    if not isinstance(name, str) or not name or name != name.strip():
        raise ClassifierKindError(f"a classifier kind needs a non-empty name without surrounding "
                                  f"spaces, got {name!r}")

    def add(f: ClassifierFactory) -> ClassifierFactory:
        if not callable(f):
            raise ClassifierKindError(f"the factory of classifier kind {name!r} must be callable, "
                                      f"got {type(f).__name__}")
        if name in _REGISTRY and not replace:
            raise ClassifierKindError(f"classifier kind {name!r} is already registered "
                                      f"(pass replace=True to override it)")
        _REGISTRY[name] = ClassifierKind(name, f, applies, description)
        return f

    return add if factory is None else add(factory)


def unregister_classifier(name: str) -> None:
    """Remove kind ``name`` (:class:`UnknownClassifierError` if it is not registered)."""
    _lookup(name)
    del _REGISTRY[name]


def classifier_kinds() -> tuple[str, ...]:
    """The registered kind names, in registration order."""
    return tuple(_REGISTRY)


def classifier_kind(name: str) -> ClassifierKind:
    """The registry entry of ``name`` (:class:`UnknownClassifierError` if none)."""
    return _lookup(name)


def classifier_applies(kind: str, env: Any) -> bool:
    """Whether registered ``kind`` can act as g for ``env``."""
    entry = _lookup(kind)
    return entry.applies is None or bool(entry.applies(env))


def _lookup(kind: Any) -> ClassifierKind:
    entry = _REGISTRY.get(kind) if isinstance(kind, str) else None
    if entry is None:
        raise UnknownClassifierError(
            f"unknown classifier kind {kind!r}; known kinds: {', '.join(_REGISTRY) or '(none)'}"
        )
    return entry


def _env_name(env: Any) -> str:
    spec = getattr(env, "spec", None)
    return spec.id if spec is not None else type(env.unwrapped).__name__


def make_classifier(
    kind: str,
    env: Any,
    train: "TrainConfig | None" = None,
    precision: str | None = None,
) -> StateActionClassifier:
    """A fresh classifier g of registered ``kind`` for ``env``.

    ``train`` None uses the classifier's own default training settings; ``precision`` (if given)
    replaces their ``precision``. Raises :class:`UnknownClassifierError` for a kind that is not
    registered and :class:`ClassifierNotApplicableError` for one that does not fit ``env``.
    """
    entry = _lookup(kind)
    if entry.applies is not None and not entry.applies(env):
        fits = [k for k, e in _REGISTRY.items() if e.applies is None or e.applies(env)]
        what = f" ({entry.description})" if entry.description else ""
        raise ClassifierNotApplicableError(
            f"classifier kind {kind!r}{what} does not apply to {_env_name(env)}; kinds that do: "
            f"{', '.join(fits) or '(none)'}"
        )
    classifier = entry.factory(env, train, precision)
    if not isinstance(classifier, StateActionClassifier):
        raise ClassifierKindError(f"the factory of classifier kind {kind!r} returned "
                                  f"{type(classifier).__name__}, not a StateActionClassifier")
    return classifier


# ---------------------------------------------------------------------------------- factory helpers
def torch_factory(path: str, **kwargs: Any) -> ClassifierFactory:
    """Factory of a :class:`~abstraction.classifiers.training.TorchClassifier` named
    ``"module:Class"``, imported at the first build; it is built as ``Class(num_actions, train,
    **kwargs)`` with ``precision`` (if given) replacing the training precision."""
    module, _, attr = path.partition(":")
    if not module or not attr:
        raise ClassifierKindError(f"torch_factory needs 'module:Class', got {path!r}")

    def factory(env: Any, train: "TrainConfig | None", precision: str | None) -> StateActionClassifier:
        cls = getattr(importlib.import_module(module), attr)
        if precision is not None:
            train = dataclasses.replace(train or cls.default_config(), precision=precision)
        return cls(num_actions(env), train, **kwargs)

    return factory


def plain_factory(cls: Callable[..., StateActionClassifier], **kwargs: Any) -> ClassifierFactory:
    """Factory of a classifier built as ``cls(num_actions, **kwargs)`` (no training settings:
    ``train`` and ``precision`` are ignored)."""
    def factory(env: Any, train: "TrainConfig | None", precision: str | None) -> StateActionClassifier:
        return cls(num_actions(env), **kwargs)

    return factory


def ensemble_factory(member: ClassifierFactory, size: int) -> ClassifierFactory:
    """Factory of an :class:`~abstraction.classifiers.ensemble.EnsembleClassifier` of ``size``
    members, each built by ``member``."""
    def factory(env: Any, train: "TrainConfig | None", precision: str | None) -> StateActionClassifier:
        from abstraction.classifiers.ensemble import EnsembleClassifier

        return EnsembleClassifier.of(lambda: member(env, train, precision), size)

    return factory


def _auto(env: Any, train: "TrainConfig | None", precision: str | None) -> StateActionClassifier:
    return make_classifier("cnn" if has_grid_actions(env) else "drn", env, train, precision)


def _drn_context_variant(name: str, description: str, **options: Any) -> None:
    """Register ``drn_context`` (row / column channels, the context layers) with further DRN options."""
    register_classifier(name, torch_factory("abstraction.classifiers.drn:DRNClassifier", coord_channels=True,
                                            global_context=True, **options),
                        applies=has_pixel_actions, description=description)


# ---------------------------------------------------------------------------------- built-ins
register_classifier("cnn", torch_factory("abstraction.classifiers.cnn:CNNClassifier"),
                    applies=has_grid_actions, description="grid-action puck worlds")
register_classifier("drn", torch_factory("abstraction.classifiers.drn:DRNClassifier"),
                    applies=has_pixel_actions, description="pixel-action puck worlds")
register_classifier("drn_coord", torch_factory("abstraction.classifiers.drn:DRNClassifier", coord_channels=True),
                    applies=has_pixel_actions, description="the DRN with row / column input channels (beyond the thesis)")
_drn_context_variant("drn_context",
                     "the DRN with row / column channels and scene-mean features before its head (beyond the thesis)")
_drn_context_variant("drn_context_product",
                     "drn_context whose context layers also see each pixel's features times their scene mean "
                     "(beyond the thesis)", context_products=True)
_drn_context_variant("drn_context_attention",
                     "drn_context with one self-attention block over the feature positions before its context "
                     "layers (beyond the thesis)", scene_attention=True)
_drn_context_variant("drn_context_relation",
                     "drn_context whose context layers also see pairwise relations over the pooled feature "
                     "positions (beyond the thesis)", scene_relations=True)
_drn_context_variant("drn_context_relation_fine",
                     "drn_context_relation over every R/4 feature position, unpooled (beyond the thesis)",
                     scene_relations=True, relation_pool=1)
_drn_context_variant("drn_context_fine",
                     "drn_context scoring every pixel from its R/4 features refined with full-resolution ones, "
                     "instead of interpolated R/4 logits (beyond the thesis)", fine_head=True)
_drn_context_variant("drn_context_pool2",
                     "drn_context on the height map averaged over 2 x 2 pixels, its logits upsampled back to every "
                     "pixel: a quarter of the compute (beyond the thesis)", input_pool=2)
register_classifier("drn_d4", torch_factory("abstraction.classifiers.drn:DRNClassifier", symmetric=True),
                    applies=has_pixel_actions,
                    description="the DRN trained on D4-augmented pairs, voting over the 8 symmetric images (beyond the thesis)")
register_classifier("drn_ensemble3", ensemble_factory(torch_factory("abstraction.classifiers.drn:DRNClassifier"), 3),
                    applies=has_pixel_actions,
                    description="three DRNs from three seeds, probabilities averaged (beyond the thesis)")
register_classifier("drn_context_ensemble3",
                    ensemble_factory(torch_factory("abstraction.classifiers.drn:DRNClassifier", coord_channels=True,
                                                   global_context=True), 3),
                    applies=has_pixel_actions,
                    description="three drn_context networks from three seeds, probabilities averaged (beyond the thesis)")
register_classifier("tree", plain_factory(TreeClassifier),
                    description="decision tree, any discrete-action env")
register_classifier("nearest", plain_factory(NearestNeighborClassifier),
                    description="1-nearest-neighbour, any discrete-action env")
register_classifier("auto", _auto, applies=is_pucks_env,
                    description="cnn for grid-action puck worlds, drn for pixel-action ones")
