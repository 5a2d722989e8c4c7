"""Shared bits of the command lines: one-line errors, progress bars, torch threads."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import Any

from tqdm import tqdm

EXPECTED_ERRORS: tuple[type[BaseException], ...] = (ValueError, FileNotFoundError, KeyError)
"""Bad-input errors that a CLI reports as one line (the library's specific errors subclass
ValueError: PipelineError, MetadataMismatchError, DatasetFormatError, CheckpointMismatchError,
TaskError, ClassifierError)."""


class CLIExit(SystemExit):
    """Raised by :func:`cli_errors` after printing the one-line message."""


@contextlib.contextmanager
def cli_errors() -> Iterator[None]:
    """Turn expected errors into ``error: <message>`` on stderr and exit status 2."""
    try:
        yield
    except EXPECTED_ERRORS as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"error: {type(exc).__name__}: {msg}", file=sys.stderr)
        raise CLIExit(2) from None
    except KeyboardInterrupt:
        print("interrupted; no partial outputs were written", file=sys.stderr)
        raise CLIExit(130) from None


def progress_bar(total: int, desc: str, enabled: bool = True) -> Any:
    """A tqdm bar on stderr (disabled: a bar that draws nothing)."""
    return tqdm(total=total, desc=desc, disable=not enabled, leave=False, dynamic_ncols=True)


def set_threads(n: int) -> None:
    """Torch intra-op threads (1 avoids oversubscription on small shared machines)."""
    import torch

    if n < 1:
        raise ValueError(f"--threads must be >= 1, got {n}")
    torch.set_num_threads(n)
