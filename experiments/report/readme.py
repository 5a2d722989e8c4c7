"""The README's results tables, made from the published reports in ``benchmarks/results``.

README.md holds each table between two markers::

    <!-- BEGIN GENERATED: table-4-1 (python -m scripts.readme_results) -->
    ...
    <!-- END GENERATED: table-4-1 -->

:func:`refresh` rewrites what lies between them from the reports' JSON (nothing else in the file
changes), so the README's numbers are the records' numbers; ``tests/test_readme_results.py``
fails when they drift apart. Publishing a report into ``benchmarks/results`` refreshes the README
(:func:`refresh_for`), and so does ``python -m scripts.readme_results``.
"""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.report.markdown import header as table_header, row
from experiments.report.predictions import tally
from experiments.report.stats import plus_minus
from experiments.report.table_4_1 import cumulative_table, headline_table
from experiments.results import atomic_write
from sim.errors import PucksError

REPO_ROOT = Path(__file__).resolve().parents[2]
"""The checkout this module belongs to."""
RESULTS_DIR = REPO_ROOT / "benchmarks" / "results"
"""Where the published reports lie (``--publish STEM`` writes ``STEM.json`` there)."""
README = REPO_ROOT / "README.md"

COMMAND = "python -m scripts.readme_results"


class ReadmeBlockError(PucksError, ValueError):
    """A generated block's markers are missing, repeated or out of order in the README."""


@dataclass(frozen=True)
class FigureColumn:
    """One Figure 4.5 column of the README: a published grid report and how to read its cell."""

    stem: str
    """The report's file name in ``benchmarks/results``, without ``.json``."""
    title: str
    """The column's title (its method and scale, in a few words)."""
    area: str | None
    """The projection (``min_block_area``) whose chosen cell the column shows; None: the report is a
    variants summary (``figure_4_5_beyond.json``), one ``cell`` per task."""


FIGURE_4_5_COLUMNS = (
    FigureColumn("figure_4_5", "the thesis's method, 300 DRN steps a fit, cell T_a 200 / T_c 0.9 declared", "1"),
    FigureColumn("figure_4_5_faithful", "the thesis's method, 1500 DRN steps a fit, cell chosen on seed 100", "1"),
    FigureColumn("figure_4_5_beyond", "beyond: g = `drn_context` + D4, data variant and cell chosen on seed 100",
                 None),
    FigureColumn("figure_4_5_ungated", "beyond: the settled g, the robust projection (area >= 8), the policy "
                 "ungated by T_c, cell chosen on seed 100", "8"),
)
"""Figure 4.5's columns in the README, from the thesis's method to the furthest beyond it."""

FIGURE_4_5_THESIS = {"stack": "near-optimal (near 10)", "component": "less effective (clearly lower)",
                     "stairs": "less effective (clearly lower)"}
"""The thesis's reading of its Figure 4.5 (a plot, no numbers printed), per task."""

GOAL = 9.0
"""Issue 17's bar for a Figure 4.5 column: mean reward >= 9 of 10 over the reported seeds."""


def _load(stem: str, results: Path) -> dict[str, Any] | None:
    path = results / f"{stem}.json"
    return json.loads(path.read_text()) if path.exists() else None


def _figure_cell(entry: dict[str, Any] | None, column: FigureColumn, seeds: int) -> str:
    """One task's chosen cell in one column: mean +- std over the reported seeds and the cell."""
    if entry is None:
        return "not run"
    cell = entry.get("cell") if column.area is None else (
        (entry.get("chosen_cell") or entry.get("best_cell") or {}).get(column.area))
    if cell is None:
        return "pending"
    where = f"T_a {cell['size_threshold']}, T_c {cell['confidence_threshold']:g}"
    if not cell["n"]:
        selection = cell.get("selection_reward")
        if selection is None:
            return "pending"
        seed = entry.get("selection_seed", "?")
        scored, of = cell.get("selection_cells_scored"), cell.get("selection_cells")
        if scored is not None and of is not None and scored < of:  # the selection seed is still choosing
            return f"pending (seed {seed} leads with {where}: {selection:.1f}, {scored} of {of} cells scored)"
        return f"pending (seed {seed} chose {where}: {selection:.1f})"
    text = plus_minus(cell["mean_reward"], cell["std_reward"])
    text = f"**{text}**" if cell["n"] >= seeds and cell["mean_reward"] >= GOAL else text
    count = f"{cell['n']} seeds" if cell["n"] >= seeds else f"{cell['n']} of {seeds} seeds so far"
    return f"{text} ({count}; {where})"


def figure_4_5_table(results: Path = RESULTS_DIR) -> list[str]:
    """Figure 4.5 in the README: a row per column (the thesis's reading, then each report's chosen
    cell per task), and the random policy's and the scripted solver's reward on the same episodes."""
    docs = {c.stem: _load(c.stem, results) for c in FIGURE_4_5_COLUMNS}
    tasks = list(FIGURE_4_5_THESIS)
    lines = table_header(["method (reward per episode, max 10; mean +- std over the reported seeds)", *tasks])
    lines.append(row(["the thesis (20 seeds)", *FIGURE_4_5_THESIS.values()]))
    for column in FIGURE_4_5_COLUMNS:
        doc = docs[column.stem]
        cells = []
        for task in tasks:
            entry = None if doc is None else doc["tasks"].get(task)
            seeds = 5 if entry is None else int((doc.get("scale") or entry["scale"])["seeds"])
            cells.append(_figure_cell(entry, column, seeds))
        lines.append(row([f"{column.title} (`{column.stem}.json`)", *cells]))
    floors = []
    for task in tasks:
        refs = next((d["tasks"][task]["references"] for d in docs.values() if d is not None and task in d["tasks"]),
                    None)
        floors.append("-" if refs is None or refs["random"]["mean_reward"] is None else
                      f"{refs['random']['mean_reward']:.2f} / {refs['scripted']['mean_reward']:.2f}")
    lines.append(row(["a random policy / the scripted solver, on the same episodes", *floors]))
    return lines


def table_4_1_table(results: Path = RESULTS_DIR) -> list[str]:
    """Table 4.1 in the README: the settled-g campaign's table in the thesis's layout."""
    doc = _load("table_4_1_settled_g", results)
    if doc is None:
        return ["Not published yet."]
    lines = headline_table(doc)
    if doc.get("predictions"):
        lines += ["", f"Predictions about single trials, committed before the trials ran and graded as they land "
                      f"(every one in `table_4_1_settled_g.md`): {tally(doc['predictions'])}."]
    return lines


def figure_4_2_table(results: Path = RESULTS_DIR) -> list[str]:
    """Figure 4.2 in the README: the cumulative reward of each method over the runs so far."""
    doc = _load("figure_4_2", results)
    return ["Not published yet."] if doc is None else cumulative_table(doc)


@dataclass(frozen=True)
class Block:
    """One generated block of the README."""

    name: str
    """The marker's name (``<!-- BEGIN GENERATED: NAME ... -->``)."""
    sources: tuple[str, ...]
    """The report stems it is made from (publishing one of them refreshes the block)."""
    lines: Callable[[Path], list[str]]
    """The block's markdown lines, from the reports in the given folder."""


BLOCKS = (
    Block("figure-4-5", tuple(c.stem for c in FIGURE_4_5_COLUMNS), figure_4_5_table),
    Block("table-4-1", ("table_4_1_settled_g",), table_4_1_table),
    Block("figure-4-2", ("figure_4_2",), figure_4_2_table),
)
"""Every generated block of the README."""


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- BEGIN GENERATED: {name} ({COMMAND}) -->", f"<!-- END GENERATED: {name} -->"


def replace_block(text: str, name: str, lines: list[str]) -> str:
    """``text`` with what lies between block ``name``'s two markers replaced by ``lines``."""
    begin, end = _markers(name)
    if text.count(begin) != 1 or text.count(end) != 1:
        raise ReadmeBlockError(f"the README needs exactly one {begin!r} and one {end!r} for block {name!r}; "
                               f"it has {text.count(begin)} and {text.count(end)}")
    start, stop = text.index(begin) + len(begin), text.index(end)
    if stop < start:
        raise ReadmeBlockError(f"block {name!r}: its END marker comes before its BEGIN marker")
    return text[:start] + "\n" + "\n".join(lines) + "\n" + text[stop:]


def regenerate(text: str, results: Path = RESULTS_DIR, blocks: Iterable[Block] = BLOCKS) -> tuple[str, list[str]]:
    """``text`` (a README) with every generated block made again from the reports in ``results``,
    and the names of the blocks that changed (each block's reports read once)."""
    changed = []
    for block in blocks:
        new = replace_block(text, block.name, block.lines(results))
        if new != text:
            changed.append(block.name)
        text = new
    return text, changed


def generate(text: str, results: Path = RESULTS_DIR, blocks: Iterable[Block] = BLOCKS) -> str:
    """``text`` (a README) with every generated block made again from the reports in ``results``."""
    return regenerate(text, results, blocks)[0]


def refresh(readme: Path | None = None, results: Path | None = None) -> bool:
    """Rewrite ``readme``'s generated blocks from ``results`` (atomically; None: :data:`README`,
    :data:`RESULTS_DIR`); True if anything changed."""
    readme, results = readme or README, results or RESULTS_DIR
    before = readme.read_text()
    after = generate(before, results)
    if after != before:
        atomic_write(readme, after.encode())
    return after != before


def refresh_for(stems: Iterable[Path]) -> bool:
    """After publishing ``stems``: refresh the README if one of them is a source of its blocks, in
    this checkout's ``benchmarks/results`` (a report published anywhere else changes nothing)."""
    sources = {s for b in BLOCKS for s in b.sources}
    if not any(Path(stem).resolve().parent == RESULTS_DIR.resolve() and Path(stem).name in sources for stem in stems):
        return False
    try:
        return refresh()
    except ReadmeBlockError as err:  # the report is written; a README edited by hand must not lose it
        print(f"warning: README.md's results tables not refreshed: {err}", file=sys.stderr)
        return False


_BLOCK = re.compile(r"<!-- BEGIN GENERATED: ([\w-]+) ")


def block_names(text: str) -> list[str]:
    """The names of the generated blocks in ``text``, in order."""
    return _BLOCK.findall(text)
