"""State-action block classifiers g behind one interface (:mod:`abstraction.classifiers.base`).

Light ones are imported here; the torch ones (``cnn``, ``drn``) are imported from their modules
so that importing this package never pulls in torch.
"""

from abstraction.classifiers.base import (
    ActionOutOfRangeError,
    ClassifierError,
    NotFittedError,
    StateActionClassifier,
    state_features,
)
from abstraction.classifiers.nearest import NearestNeighborClassifier
from abstraction.classifiers.tree import TreeClassifier

__all__ = [
    "ActionOutOfRangeError",
    "ClassifierError",
    "NearestNeighborClassifier",
    "NotFittedError",
    "StateActionClassifier",
    "TreeClassifier",
    "state_features",
]
