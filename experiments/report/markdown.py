"""Markdown tables for the reports' ``STEM.md`` files."""

from __future__ import annotations

from collections.abc import Sequence


def row(cells: Sequence[str]) -> str:
    """One table row: ``| a | b |``."""
    return "| " + " | ".join(cells) + " |"


def header(titles: Sequence[str]) -> list[str]:
    """A table's title row and its rule."""
    return [row(titles), "|" + "---|" * len(titles)]
