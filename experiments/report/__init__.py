"""Summaries and plots of the experiments, made from their ledgers' records (one module each)."""

from __future__ import annotations

import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from experiments.campaign.experiment import Report
from experiments.results import atomic_write, write_json

__all__ = ["Report", "publish", "run_info"]


def run_info(wall_s: float, ledger: Path, **counts: Any) -> dict[str, Any]:
    """What a campaign call did, for the ``run`` field of its JSON."""
    return {"wall_s": wall_s, **counts, "results_file": str(ledger),
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "machine": {"python": platform.python_version(), "platform": platform.platform()}}


def publish(stems: list[Path], doc: dict[str, Any], plot: Callable[[Path], Any],
            markdown: str | None = None) -> None:
    """Write ``doc`` as ``STEM.json``, ``plot(STEM.png)`` and, where given, ``markdown`` as
    ``STEM.md`` at every stem (each atomically); then, where a stem is one the README's results
    tables are made from, in this checkout's ``benchmarks/results``, those tables again."""
    from experiments.report.readme import refresh_for  # it reads the reports' modules, which import this one

    for stem in stems:
        write_json(stem.with_suffix(".json"), doc)
        plot(stem.with_suffix(".png"))
        if markdown is not None:
            atomic_write(stem.with_suffix(".md"), markdown.encode())
    refresh_for(stems)
