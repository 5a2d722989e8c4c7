"""The thesis experiments' names on the command line: each one a campaign script and its defaults
(:mod:`scripts.reproduce` runs them, :mod:`scripts.campaign_queue` checks and queues them)."""

from __future__ import annotations

EXPERIMENTS = {
    "figure-4-5": ("scripts.grid_search", {"--out": "runs/figure_4_5", "--publish": "figure_4_5"}),
    "table-4-1": ("scripts.transfer_table", {"--out": "runs/table_4_1", "--publish": "table_4_1"}),
    "figure-4-2": ("scripts.transfer_table", {"--preset": "figure-4-2", "--out": "runs/figure_4_2",
                                              "--publish": "figure_4_2"}),
}
"""Experiment name -> (campaign script, its defaults here)."""


def resolve(name: str, argv: list[str]) -> tuple[str, list[str]]:
    """The campaign script of experiment ``name`` and the command line it gets: ``argv`` with the
    experiment's defaults in front where ``argv`` does not give them."""
    module, defaults = EXPERIMENTS[name]
    given = {a.split("=", 1)[0] for a in argv if a.startswith("--")}
    if given & {"--tiny", "--full"}:
        given.add("--preset")  # a preset flag given on the command line wins
    if "--out" in given and "--publish-dir" not in given:
        given.add("--publish")  # the default --publish belongs to the default --out
    extra = [v for flag, value in defaults.items() if flag not in given for v in (flag, value)]
    return module, [*extra, *argv]
