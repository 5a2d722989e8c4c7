"""The one rule for the header of a file this project writes and reads back (a checkpoint, a
dataset): it names its format and version, and a reader refuses any other with an error that
names the file and both versions."""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any


def check_version(path: str | os.PathLike[str], found: Any, expected: int, error: type[Exception]) -> None:
    """Raise ``error`` unless the file at ``path`` has format version ``expected``."""
    if found != expected:
        raise error(f"{path} has format version {found}, this code reads version {expected}")


def check_header(path: str | os.PathLike[str], payload: Any, format_name: str, version: int,
                 error: type[Exception], what: str) -> None:
    """Raise ``error`` unless ``payload`` (a loaded file) is a mapping whose ``format`` is
    ``format_name`` and whose ``version`` is ``version``; ``what`` names the kind of file in
    the message ("an OPI checkpoint")."""
    if not isinstance(payload, Mapping) or payload.get("format") != format_name:
        raise error(f"{path} is not {what}")
    check_version(path, payload.get("version"), version, error)
