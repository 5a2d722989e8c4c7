"""Resumable fits of the torch classifiers: the training loop's state saved while it runs.

OPI's own checkpoint (:mod:`abstraction.opi_checkpoint`) is written between fits, so an
interrupted run loses the fit in flight; at 112 px the first fit of a Table 4.1 source partition
alone is about half an hour of one core. Inside a :meth:`~abstraction.classifiers.base.
StateActionClassifier.resumable_fits` block, :func:`~abstraction.classifiers.training.
train_pairs` writes its progress every ``every_seconds`` to a file named by the fit's key, and a
fit that finds its own key's file continues from it, to the weights an uninterrupted fit ends
with.

The key (:func:`fit_key`) digests everything the fit's result depends on: the initial weights
(which carry the seed, the architecture and a warm start), the pairs, the labels, the number of
blocks, the seed and the training settings. A file is therefore only ever resumed by the very
fit that wrote it; files of other fits are not read (and :func:`remove_fit_progress` clears them
when the caller's run ends).

A progress file is a pickled dict: ``format``, ``version``, ``key`` and ``progress``, a
:class:`FitProgress` (a cache file likewise, with ``fit``, a :class:`FinishedFit`).

With a ``cache`` folder (:class:`FitCheckpointing`), a finished fit is also kept there as
:class:`FinishedFit` under its key, and a later fit with the same key (another OPI run on the same
data whose partition is the same so far: a neighbouring cell of a grid search, a source's
partition at other thresholds) takes it instead of training again. Because the key digests every
input, every image included, and the loop's torch RNG state after the fit is kept too, a reused
fit leaves the classifier and the process exactly as training would have (on the same machine,
torch version and thread count, which the key also holds).
"""

from __future__ import annotations

import hashlib
import os
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from abstraction.classifiers.base import ClassifierError
from sim.atomic import atomic_path
from sim.config_fields import config_values
from sim.file_header import check_header

FIT_PROGRESS_FORMAT = "fit-progress"
FIT_PROGRESS_VERSION = 1
FINISHED_FIT_FORMAT = "finished-fit"
FINISHED_FIT_VERSION = 1


class FitCheckpointError(ClassifierError):
    """A progress file that cannot be resumed: unreadable, or another format version."""


@dataclass(frozen=True)
class FitCheckpointing:
    """Where and how often a fit saves its progress."""

    stem: Path
    """Path prefix of the progress files: a fit with key ``k`` writes ``{stem}.fit-{k}``."""
    every_seconds: float = 60.0
    """Wall-clock seconds between two saves (0: after every step, for tests)."""
    cache: Path | None = None
    """Folder of finished fits, shared by every run that may repeat one (None: none kept)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "stem", Path(self.stem))
        if self.cache is not None:
            object.__setattr__(self, "cache", Path(self.cache))
        if not self.every_seconds >= 0:
            raise ClassifierError(f"every_seconds must be >= 0, got {self.every_seconds}")

    def path(self, key: str) -> Path:
        """The progress file of the fit with ``key``."""
        return self.stem.with_name(f"{self.stem.name}.fit-{key}")

    def finished_path(self, key: str) -> Path | None:
        """The cache's file of the finished fit with ``key`` (None without a cache)."""
        return None if self.cache is None else self.cache / f"{key}.fit"


@dataclass
class FitProgress:
    """The training loop's state after ``step`` steps: everything the next step reads."""

    step: int
    model: dict[str, torch.Tensor]
    optimizer: dict[str, Any]
    scheduler: dict[str, Any]
    numpy_rng: dict[str, Any]
    """``bit_generator.state`` of the loop's generator (batches, symmetries)."""
    torch_rng: torch.Tensor
    order: np.ndarray
    """The current epoch's permutation of the balanced pool."""
    cursor: int
    best_accuracy: float
    best_step: int
    best_state: dict[str, torch.Tensor] | None
    history: list[tuple[int, float, float]] = field(default_factory=list)
    losses: list[float] = field(default_factory=list)
    """Training losses since the last evaluation."""
    seconds: float = 0.0
    """Wall-clock seconds the fit had run when saved, over all its sessions."""
    core_seconds: float = 0.0
    """CPU seconds likewise."""


@dataclass
class FinishedFit:
    """What a finished fit leaves: the kept weights, the loop's torch RNG state, and the values
    :func:`~abstraction.classifiers.training.train_pairs` returns."""

    model: dict[str, torch.Tensor]
    torch_rng: torch.Tensor
    report: Any
    """The fit's :class:`~abstraction.classifiers.training.TrainReport` (its seconds: the
    original fit's)."""
    held_logits: np.ndarray
    held_labels: np.ndarray


def _update_array(h: "hashlib._Hash", arr: np.ndarray) -> None:
    arr = np.ascontiguousarray(arr)
    h.update(str((arr.dtype.str, arr.shape)).encode())
    h.update(arr.tobytes())


def fit_key(model: torch.nn.Module, images: torch.Tensor, holding: torch.Tensor,
            state_index: np.ndarray, actions: np.ndarray, labels: np.ndarray, config: Any,
            seed: int) -> str:
    """A 16-hex-digit digest of one fit's inputs (``config``: a dataclass, the training settings):
    the initial weights, every image's bytes (under 1% of even a 50-step fit: ``benchmarks/
    fit_cache.py``), the pairs, the seed, and the torch version and thread count the numbers
    depend on; and any structure the weights do not show (a model's ``fit_key_options()``, e.g.
    the DRN's ``input_pool``; none at the defaults, so earlier keys stand)."""
    h = hashlib.blake2b(digest_size=8)
    for name, tensor in sorted(model.state_dict().items()):
        h.update(name.encode())
        _update_array(h, tensor.detach().float().cpu().numpy())
    options = model.fit_key_options() if hasattr(model, "fit_key_options") else {}
    if options:
        h.update(repr(sorted(options.items())).encode())
    flat = images.detach().cpu().contiguous()
    h.update(str((str(flat.dtype), tuple(flat.shape))).encode())
    h.update(flat.reshape(-1).view(torch.uint8).numpy())
    _update_array(h, holding.detach().cpu().numpy())
    for arr in (state_index, actions, labels):
        _update_array(h, np.asarray(arr, dtype=np.int64))
    h.update(repr(sorted(config_values(config).items())).encode())  # new fields at their defaults keep old keys
    h.update(str((int(seed), torch.__version__, torch.get_num_threads())).encode())
    return h.hexdigest()


def _save(path: Path, key: str, format_name: str, version: int, field_name: str, value: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": format_name, "version": version, "key": key, field_name: value}
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            torch.save(payload, fh, pickle_protocol=pickle.HIGHEST_PROTOCOL)


def _load(path: Path | None, key: str, format_name: str, version: int, field_name: str, what: str) -> Any:
    """The ``field_name`` saved at ``path`` under ``key``, None without a file; :class:`FitCheckpointError`
    for a file that is not ``what``, of another version, or of another key (a name that lies)."""
    if path is None or not path.exists():
        return None
    try:
        with open(path, "rb") as fh:
            payload = torch.load(fh, map_location="cpu", weights_only=False)
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, RuntimeError) as exc:
        raise FitCheckpointError(f"{path} is not a readable {what}: {exc}") from exc
    check_header(path, payload, format_name, version, FitCheckpointError, f"a {what}")
    if payload.get("key") != key:
        raise FitCheckpointError(f"{path} holds the fit {payload.get('key')!r}, not {key!r}")
    return payload[field_name]


def save_fit_progress(path: Path, key: str, progress: FitProgress) -> None:
    """Write ``progress`` to ``path`` atomically."""
    _save(path, key, FIT_PROGRESS_FORMAT, FIT_PROGRESS_VERSION, "progress", progress)


def load_fit_progress(path: Path, key: str) -> FitProgress | None:
    """The progress saved at ``path`` for the fit with ``key``; None when there is no such file
    (:class:`FitCheckpointError` for a file that is not one, of another version or key)."""
    return _load(path, key, FIT_PROGRESS_FORMAT, FIT_PROGRESS_VERSION, "progress", "fit progress file")


def save_finished_fit(path: Path, key: str, fit: FinishedFit) -> None:
    """Write ``fit`` to the cache file ``path`` atomically."""
    _save(path, key, FINISHED_FIT_FORMAT, FINISHED_FIT_VERSION, "fit", fit)


def load_finished_fit(path: Path | None, key: str) -> FinishedFit | None:
    """The finished fit with ``key`` cached at ``path``; None when there is none
    (:class:`FitCheckpointError` for a file that is not one, of another version or key)."""
    return _load(path, key, FINISHED_FIT_FORMAT, FINISHED_FIT_VERSION, "fit", "finished-fit file")


def remove_fit_progress(stem: str | os.PathLike[str]) -> int:
    """Delete every progress file of ``stem`` (a run's leftovers); returns how many."""
    stem = Path(stem)
    removed = 0
    if stem.parent.is_dir():
        for path in stem.parent.glob(f"{stem.name}.fit-*"):
            path.unlink(missing_ok=True)
            removed += 1
    return removed
