"""Cached job values on disk, and how they travel to a worker.

An :class:`Artifact` is one file a job's value is kept in, with the codec that writes and reads
it. Every write is atomic, so an artifact that exists is complete. A job's input travels to a
local worker as the artifact itself (the worker reads the file: the pool pipe carries a path, not
a dataset) and to a Ray worker as an object in Ray's store (workers may not share this disk);
:func:`resolve` turns either into the value.
"""

from __future__ import annotations

import io
import json
import pickle
from dataclasses import dataclass
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from experiments.campaign.config import CampaignError
from experiments.results import atomic_write, write_json

CODECS = ("pickle", "transitions", "json", "torch")
"""How an artifact's value is stored: any picklable object, a Transitions dataset (.npz), a JSON
value, or a torch state dict."""


@dataclass(frozen=True)
class Artifact:
    """One cached value: ``path`` and its ``codec`` (one of :data:`CODECS`).

    ``fallbacks`` are copies of the same value elsewhere (the same file in a campaign's
    ``reuse_from`` folders, see :meth:`in_folder`): where ``path`` is missing the first existing
    one is read, and none is ever written. The file names the job builders give their artifacts
    carry the fingerprint of the settings they depend on, so a same-named file is the same value.
    """

    path: Path
    codec: str = "pickle"
    fallbacks: tuple[Path, ...] = ()

    def __post_init__(self) -> None:
        if self.codec not in CODECS:
            raise CampaignError(f"unknown artifact codec {self.codec!r}; expected one of {CODECS}")
        object.__setattr__(self, "path", Path(self.path))
        object.__setattr__(self, "fallbacks", tuple(Path(f) for f in self.fallbacks))

    @classmethod
    def in_folder(cls, out: str | Path, relative: str | Path, codec: str = "pickle",
                  reuse_from: Iterable[str | Path] = ()) -> Artifact:
        """The artifact ``relative`` of the campaign folder ``out``, falling back to the same
        relative path in each ``reuse_from`` folder (in order)."""
        relative = Path(relative)
        if relative.is_absolute() or ".." in relative.parts:
            raise CampaignError(f"an artifact's path must lie inside its campaign folder, got {str(relative)!r}")
        return cls(Path(out) / relative, codec, tuple(Path(d) / relative for d in reuse_from))

    @property
    def readable(self) -> Path | None:
        """The file :meth:`load` reads: ``path`` if it exists, else the first existing fallback."""
        return next((p for p in (self.path, *self.fallbacks) if p.exists()), None)

    def exists(self) -> bool:
        return self.readable is not None

    def save(self, value: Any) -> None:
        """Write ``value`` atomically."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.codec == "transitions":
            value.save(self.path)
        elif self.codec == "json":
            write_json(self.path, value)
        elif self.codec == "torch":
            import torch

            buf = io.BytesIO()
            torch.save(value, buf)
            atomic_write(self.path, buf.getvalue())
        else:
            atomic_write(self.path, pickle.dumps(value))

    def load(self) -> Any:
        path = self.readable
        if path is None:
            raise CampaignError(f"cached value {self.path} is missing"
                                + (f" (and so are its copies {', '.join(map(str, self.fallbacks))})"
                                   if self.fallbacks else ""))
        if self.codec == "transitions":
            from abstraction.transitions import Transitions

            return Transitions.load(path)
        if self.codec == "json":
            return json.loads(path.read_text())
        if self.codec == "torch":
            import torch

            return torch.load(io.BytesIO(path.read_bytes()), map_location="cpu", weights_only=True)
        return pickle.loads(path.read_bytes())


def resolve(value: Any) -> Any:
    """A job input as its value: an :class:`Artifact` is read, anything else is returned as is."""
    return value.load() if isinstance(value, Artifact) else value
