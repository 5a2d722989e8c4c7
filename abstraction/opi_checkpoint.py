"""OPI's resumable checkpoint: the state between two iterations, written atomically after every
fit, so that an interrupted :func:`~abstraction.opi.online_partition_iteration` continues where it
stopped instead of starting over (a partition of the 112 px source datasets takes more than an
hour of one core).

A checkpoint is a pickled dict: ``format`` and ``version``, a signature of the transitions and of
the :class:`~abstraction.opi.OPIConfig` it was made with, and the loop's state
(:class:`OPIState`: the labels, the projection of the next states, the counters and g itself).
Every fit is seeded by ``config.seed`` (and a merge by ``config.seed`` plus the iteration), so the
state holds all a resumed run needs to end exactly as an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pickle
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from abstraction.classifiers.base import StateActionClassifier
from abstraction.errors import AbstractionError
from abstraction.transitions import Transitions
from sim.atomic import atomic_path
from sim.file_header import check_header

OPI_CHECKPOINT_FORMAT = "opi-checkpoint"
OPI_CHECKPOINT_VERSION = 1


class OPICheckpointError(AbstractionError):
    """An OPI checkpoint that cannot be resumed here: not a checkpoint, another format version,
    or one made for other transitions, another config or another kind of classifier (the
    message names what differs)."""


@dataclass
class OPIState:
    """OPI's loop state after ``iterations`` iterations: everything the next iteration reads."""

    labels: np.ndarray
    """State-action block of every transition, ``(N,)`` int."""
    num_blocks: int
    """Number of state-action blocks in ``labels``."""
    projection: Any
    """The next states projected by ``classifier`` fitted on ``labels`` (an
    :class:`abstraction.opi.Projection`; typed loosely because :mod:`abstraction.opi` imports this
    module)."""
    classifier: StateActionClassifier
    """g, fitted on ``labels``."""
    iterations: int = 0
    """Iterations completed (0: after the first fit)."""
    merges: int = 0
    """Merge steps that changed the partition so far."""
    seen_after_merge: set[bytes] = field(default_factory=set)
    """Canonical partitions reached by a merge (for the ``"cycle"`` stop)."""
    core_seconds: float = 0.0
    """CPU time [s] this OPI run had spent when the state was saved, over all its sessions."""
    wall_seconds: float = 0.0
    """Wall-clock time [s] it had spent, likewise."""
    fits: int = 0
    """Fits of g this run has made so far, over all its sessions (reused ones included)."""
    reused_fits: int = 0
    """Of those, the fits taken from a fit cache instead of trained."""


def transitions_signature(transitions: Transitions) -> str:
    """A digest of ``transitions``: every action, reward and done, and a strided sample of the
    states and next states (hashing all 10k 112 x 112 images would cost seconds a save)."""
    h = hashlib.blake2b(digest_size=16)
    n = len(transitions)
    h.update(np.int64(n).tobytes())
    for arr in (transitions.actions, transitions.rewards, transitions.dones):
        h.update(np.ascontiguousarray(arr).tobytes())
    step = max(1, n // 64)
    for states in (transitions.states, transitions.next_states):
        named = sorted(states.items()) if isinstance(states, Mapping) else [("", states)]
        for name, arr in named:
            h.update(name.encode())
            h.update(np.ascontiguousarray(np.asarray(arr)[::step]).tobytes())
    return h.hexdigest()


def config_signature(config: Any) -> dict[str, Any]:
    """The fields of ``config`` (an :class:`abstraction.opi.OPIConfig`, or any dataclass)."""
    return dataclasses.asdict(config)


def save_opi_checkpoint(path: str | os.PathLike[str], state: OPIState, config: Any,
                        transitions: Transitions) -> Path:
    """Write ``state`` to ``path`` atomically; returns the path."""
    payload = {
        "format": OPI_CHECKPOINT_FORMAT,
        "version": OPI_CHECKPOINT_VERSION,
        "transitions": transitions_signature(transitions),
        "config": config_signature(config),
        "classifier_type": type(state.classifier).__qualname__,
        "state": dataclasses.replace(state, seen_after_merge=set(state.seen_after_merge)),
    }
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            pickle.dump(payload, fh, protocol=pickle.HIGHEST_PROTOCOL)
    return Path(path)


def load_opi_checkpoint(path: str | os.PathLike[str], config: Any, transitions: Transitions,
                        classifier: StateActionClassifier) -> OPIState:
    """Read the state saved at ``path``, checking that it was made for these ``transitions``, this
    ``config`` and a classifier of ``classifier``'s type; raises :class:`OPICheckpointError`."""
    try:
        with open(path, "rb") as fh:
            payload = pickle.load(fh)
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError) as exc:
        raise OPICheckpointError(f"{path} is not a readable OPI checkpoint: {exc}") from exc
    check_header(path, payload, OPI_CHECKPOINT_FORMAT, OPI_CHECKPOINT_VERSION, OPICheckpointError,
                 "an OPI checkpoint")
    if payload["transitions"] != transitions_signature(transitions):
        raise OPICheckpointError(f"{path} was made for other transitions")
    saved, current = payload["config"], config_signature(config)
    differ = sorted(k for k in saved.keys() | current.keys() if saved.get(k) != current.get(k))
    if differ:
        details = ", ".join(f"{k}: {saved.get(k)!r} there, {current.get(k)!r} here" for k in differ)
        raise OPICheckpointError(f"{path} was made with another OPI config ({details})")
    if payload["classifier_type"] != type(classifier).__qualname__:
        raise OPICheckpointError(f"{path} holds a {payload['classifier_type']}, not a "
                                 f"{type(classifier).__qualname__}")
    return payload["state"]
