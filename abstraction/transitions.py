"""A set of transitions as plain numpy arrays, with a versioned ``.npz`` format.

States (and next states) are either one array of shape ``(N, ...)`` or a dict of named arrays
that share the leading length ``N`` (the puck world stores ``{'heightmap': (N, R, R) uint16
millimetres, 'holding': (N,) int8}``). Everything downstream (classifiers, OPI) accepts both
forms through the small helpers :func:`num_states`, :func:`take_states` and
:func:`concat_states`.

File layout: arrays are stored under ``states`` / ``next_states`` (array form) or
``states/<name>`` / ``next_states/<name>`` (dict form), plus ``actions``, ``rewards``, ``dones``,
``__format__`` (the format version) and ``__metadata__`` (a JSON string, e.g. task name and
resolution, so that scripts can refuse a dataset recorded for another task).
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Union

import numpy as np

from abstraction.errors import AbstractionError
from sim.atomic import atomic_path
from sim.file_header import check_version

FORMAT_VERSION = 1

StateBatch = Union[np.ndarray, dict[str, np.ndarray]]


class TransitionsError(AbstractionError):
    """Base class of every error about a transition set or a dataset file."""


LengthMismatchError = TransitionsError
"""Arrays that must share their leading length do not: a :class:`TransitionsError`."""


class DatasetFormatError(TransitionsError):
    """A ``.npz`` file is corrupt, truncated, lacks a required array or was written in a format
    version this code does not read."""


DatasetVersionError = DatasetFormatError
"""A ``.npz`` file of another format version: a :class:`DatasetFormatError`."""


class MetadataMismatchError(TransitionsError):
    """A dataset was recorded for another task / resolution than the caller expects."""


def num_states(states: StateBatch) -> int:
    """Leading length of a state batch; for a dict every entry must agree."""
    if isinstance(states, Mapping):
        if not states:
            raise TransitionsError("a dict of states must have at least one entry")
        lengths = {name: len(np.asarray(arr)) for name, arr in states.items()}
        if len(set(lengths.values())) != 1:
            raise LengthMismatchError(f"state entries have different lengths: {lengths}")
        return next(iter(lengths.values()))
    return len(np.asarray(states))


def take_states(states: StateBatch, index: np.ndarray | slice) -> StateBatch:
    """Select rows of a state batch (array or dict form)."""
    if isinstance(states, Mapping):
        return {name: np.asarray(arr)[index] for name, arr in states.items()}
    return np.asarray(states)[index]


def concat_states(batches: list[StateBatch]) -> StateBatch:
    """Concatenate state batches of the same form along the first axis."""
    if not batches:
        raise TransitionsError("cannot concatenate an empty list of state batches")
    if isinstance(batches[0], Mapping):
        keys = set(batches[0])
        for b in batches:
            if not isinstance(b, Mapping) or set(b) != keys:
                raise TransitionsError(f"state batches have different entries: {sorted(keys)}")
        return {k: np.concatenate([np.asarray(b[k]) for b in batches]) for k in sorted(keys)}
    return np.concatenate([np.asarray(b) for b in batches])


def _as_states(states: Any, what: str) -> StateBatch:
    if isinstance(states, Mapping):
        out = {str(k): np.asarray(v) for k, v in states.items()}
        for k in out:
            if "/" in k:
                raise TransitionsError(f"{what} entry name {k!r} must not contain '/'")
        num_states(out)  # validates equal lengths
        return out
    arr = np.asarray(states)
    if arr.ndim == 0:
        raise TransitionsError(f"{what} must have a leading batch axis, got a scalar")
    return arr


@dataclass
class Transitions:
    """``N`` transitions ``(s, a, r, s', done)``.

    ``dones[i]`` means ``next_states[i]`` is *terminal* (the task ended there); a time-limit
    truncation is not terminal and should be stored as ``False``.
    """

    states: StateBatch
    actions: np.ndarray
    rewards: np.ndarray
    next_states: StateBatch
    dones: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.states = _as_states(self.states, "states")
        self.next_states = _as_states(self.next_states, "next_states")
        self.actions = np.asarray(self.actions)
        if self.actions.ndim != 1 or not np.issubdtype(self.actions.dtype, np.integer):
            raise TransitionsError(
                f"actions must be a 1-D integer array, got shape {self.actions.shape} "
                f"dtype {self.actions.dtype}"
            )
        self.actions = self.actions.astype(np.int64, copy=False)
        self.rewards = np.asarray(self.rewards, dtype=np.float64)
        self.dones = np.asarray(self.dones).astype(bool, copy=False)
        lengths = {
            "states": num_states(self.states),
            "actions": len(self.actions),
            "rewards": len(self.rewards),
            "next_states": num_states(self.next_states),
            "dones": len(self.dones),
        }
        if len(set(lengths.values())) != 1:
            raise LengthMismatchError(f"transition arrays have different lengths: {lengths}")
        if isinstance(self.states, dict) != isinstance(self.next_states, dict):
            raise TransitionsError("states and next_states must both be arrays or both dicts")
        if np.any(self.actions < 0):
            bad = int(self.actions[self.actions < 0][0])
            raise TransitionsError(f"actions must be non-negative, found {bad}")
        if not isinstance(self.metadata, dict):
            raise TransitionsError(f"metadata must be a dict, got {type(self.metadata).__name__}")

    def __len__(self) -> int:
        return len(self.actions)

    def subset(self, index: np.ndarray | slice) -> "Transitions":
        """The transitions selected by an index array, mask or slice (metadata shared)."""
        return Transitions(
            take_states(self.states, index),
            self.actions[index],
            self.rewards[index],
            take_states(self.next_states, index),
            self.dones[index],
            dict(self.metadata),
        )

    @staticmethod
    def concatenate(parts: list["Transitions"]) -> "Transitions":
        """Join transition sets; metadata is taken from the first part."""
        if not parts:
            raise TransitionsError("cannot concatenate an empty list of transition sets")
        return Transitions(
            concat_states([p.states for p in parts]),
            np.concatenate([p.actions for p in parts]),
            np.concatenate([p.rewards for p in parts]),
            concat_states([p.next_states for p in parts]),
            np.concatenate([p.dones for p in parts]),
            dict(parts[0].metadata),
        )

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write an ``.npz`` atomically (temporary file, then ``os.replace``)."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
        arrays: dict[str, np.ndarray] = {
            "__format__": np.array(FORMAT_VERSION, dtype=np.int64),
            "__metadata__": np.array(json.dumps(self.metadata, sort_keys=True)),
            "actions": self.actions,
            "rewards": self.rewards,
            "dones": self.dones,
        }
        for prefix, batch in (("states", self.states), ("next_states", self.next_states)):
            if isinstance(batch, dict):
                for name, arr in batch.items():
                    arrays[f"{prefix}/{name}"] = arr
            else:
                arrays[prefix] = batch
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(
        cls, path: str | os.PathLike[str], expect_metadata: Mapping[str, Any] | None = None
    ) -> "Transitions":
        """Read a file written by :meth:`save`.

        ``expect_metadata``: entries that must match the file's metadata exactly (e.g.
        ``{'task': 'stack', 'resolution': 112}``); a difference raises
        :class:`MetadataMismatchError` naming the key and both values.
        """
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"no dataset file at {path}")
        try:
            with np.load(path, allow_pickle=False) as data:
                files = {name: data[name] for name in data.files}
        except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError) as exc:
            raise DatasetFormatError(f"{path} is not a readable transitions .npz: {exc}") from exc
        if "__format__" not in files:
            raise DatasetFormatError(f"{path} has no '__format__' entry; not a transitions file")
        check_version(path, int(files["__format__"]), FORMAT_VERSION, DatasetVersionError)
        for required in ("actions", "rewards", "dones", "__metadata__"):
            if required not in files:
                raise DatasetFormatError(f"{path} lacks the required array {required!r}")
        try:
            metadata = json.loads(str(files["__metadata__"]))
        except json.JSONDecodeError as exc:
            raise DatasetFormatError(f"{path} has corrupt metadata JSON: {exc}") from exc

        def states_of(prefix: str) -> StateBatch:
            if prefix in files:
                return files[prefix]
            named = {k[len(prefix) + 1 :]: v for k, v in files.items() if k.startswith(prefix + "/")}
            if not named:
                raise DatasetFormatError(f"{path} lacks the required array {prefix!r}")
            return named

        try:
            out = cls(
                states_of("states"),
                files["actions"],
                files["rewards"],
                states_of("next_states"),
                files["dones"],
                metadata,
            )
        except TransitionsError as exc:
            raise DatasetFormatError(f"{path}: {exc}") from exc
        if expect_metadata:
            check_metadata(out.metadata, expect_metadata, source=str(path))
        return out


def check_metadata(
    metadata: Mapping[str, Any], expected: Mapping[str, Any], source: str = "dataset"
) -> None:
    """Raise :class:`MetadataMismatchError` if any expected key differs (or is missing)."""
    for key, want in expected.items():
        if key not in metadata:
            raise MetadataMismatchError(f"{source} has no metadata {key!r} (expected {want!r})")
        if metadata[key] != want:
            raise MetadataMismatchError(
                f"{source} was recorded with {key}={metadata[key]!r}, expected {key}={want!r}"
            )
