"""A campaign driver as one value: what a command line needs to run an experiment and report it.

An experiment defines its config dataclass (a :class:`~experiments.campaign.CampaignConfig` with
presets), its jobs, its report and one :class:`Experiment` binding them (a new experiment can do
all of it in one module; Figure 4.5 and Table 4.1 keep jobs and reports apart, the driver in the
report module); one line in :mod:`experiments.registry` names it, and ``python -m
scripts.campaign NAME`` runs it with flags generated from the config.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

Report = tuple[dict[str, Any], Callable[[Path], Any], list[str]]
"""What a driver's report gives: the JSON document, a function drawing its PNG at a path, and
the console lines."""


@dataclass(frozen=True)
class Experiment:
    """An experiment driver."""

    name: str
    """Registry name (``figure_4_5``)."""
    config: type
    """Its config dataclass."""
    presets: Mapping[str, Callable[[], Any]]
    """Named configs to start from; ``reported`` is the default (``tiny`` and ``full`` get flags)."""
    run: Callable[[Any, Path, Callable[[dict[str, Any]], None]], Any]
    """``run(config, out, on_record)``: runs the campaign; returns stats with ``new``,
    ``skipped`` and ``wall_s``."""
    total: Callable[[Any], int]
    """Records a complete campaign of ``config`` has."""
    finished: Callable[[Any, Path], int]
    """Records of ``config`` already in the ledger under ``out``."""
    report: Callable[[Any, Any, str, Path], Report]
    """``report(config, stats, command, out)``."""
    description: str = ""
    """One paragraph for ``--help``."""
    out_default: str = "runs/campaign"
    """Default campaign folder."""
    output_name: Callable[[Any], str] = lambda config: "results"
    """Stem of the JSON / PNG pair for ``config``."""
    unit: str = "records"
    """What the progress bar counts."""
    describe: Callable[[dict[str, Any]], str | None] = lambda record: record.get("key")
    """A record's progress note (None: the record does not count)."""
    legacy_flags: Mapping[str, str] = field(default_factory=dict)
    """Flags of earlier versions -> the config's (``--trials`` -> ``--seeds``)."""
    plan: Callable[[Any, Path], Any] | None = None
    """``plan(config, out)``: what the campaign has left (a :class:`~experiments.campaign.plan.
    CampaignPlan`, for ``--plan``); None: the driver offers no plan."""
    markdown: Callable[[dict[str, Any]], str] | None = None
    """``markdown(doc)``: the report's per-record tables, written as ``STEM.md`` beside the JSON and
    PNG (made from the JSON document alone, so ``--report-only`` rebuilds it); None: none."""
