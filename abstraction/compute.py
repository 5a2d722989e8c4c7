"""Where and how the project's networks compute: torch threads (and, with them, devices).

Shared by the classifiers and the learners above them, and by the experiment runners that set up
worker processes, so no library module needs the command lines for it.
"""

from __future__ import annotations

from sim.errors import PucksError


class ComputeError(PucksError, ValueError):
    """A bad thread count or device name."""


def set_threads(n: int) -> None:
    """Torch intra-op threads (1 avoids oversubscription on small shared machines)."""
    import torch

    if not isinstance(n, int) or n < 1:
        raise ComputeError(f"threads must be an integer >= 1, got {n!r}")
    torch.set_num_threads(n)
