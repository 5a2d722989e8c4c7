"""The thesis's experiments at the reported scale, each one command, results published to benchmarks/results.

    python -m scripts.reproduce figure-4-5 [grid-search flags]   # thesis Figure 4.5 (runs/figure_4_5)
    python -m scripts.reproduce figure-4-5 --full                 # the thesis scale
    python -m scripts.reproduce table-4-1 [transfer-table flags]  # thesis Table 4.1 (runs/table_4_1)
    python -m scripts.reproduce figure-4-2                        # thesis Figure 4.2, 4 x 4 grid world

Each name is a campaign script, a preset of its config and where it writes: ``figure-4-5`` is
:mod:`scripts.grid_search` at its reported defaults with ``--out runs/figure_4_5 --publish
figure_4_5``; ``table-4-1`` is :mod:`scripts.transfer_table` with ``--out runs/table_4_1
--publish table_4_1``; ``figure-4-2`` the same script with the preset ``TableConfig.figure_4_2()``.
All are resumable, and every flag of the underlying script passes through (a flag given here wins).
A run given its own ``--out`` is the user's own run: it writes there and publishes to
``benchmarks/results`` only with an explicit ``--publish NAME`` (or, under the default name, to
an explicit ``--publish-dir DIR``), so a run elsewhere (a report of another ledger, a trial)
never overwrites the reported results.
"""

from __future__ import annotations

import importlib
import sys

EXPERIMENTS = {
    "figure-4-5": ("scripts.grid_search", {"--out": "runs/figure_4_5", "--publish": "figure_4_5"}),
    "table-4-1": ("scripts.transfer_table", {"--out": "runs/table_4_1", "--publish": "table_4_1"}),
    "figure-4-2": ("scripts.transfer_table", {"--preset": "figure-4-2", "--out": "runs/figure_4_2",
                                              "--publish": "figure_4_2"}),
}
"""Experiment name -> (campaign script, its defaults here)."""


def main(argv: list[str] | None = None) -> object:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    name, rest = argv[0], argv[1:]
    if name not in EXPERIMENTS:
        print(f"error: unknown experiment {name!r}; expected one of {sorted(EXPERIMENTS)}", file=sys.stderr)
        raise SystemExit(2)
    module, defaults = EXPERIMENTS[name]
    given = {a.split("=", 1)[0] for a in rest if a.startswith("--")}
    if given & {"--tiny", "--full"}:
        given.add("--preset")  # a preset flag given on the command line wins
    if "--out" in given and "--publish-dir" not in given:
        given.add("--publish")  # the default --publish belongs to the default --out
    extra = [v for flag, value in defaults.items() if flag not in given for v in (flag, value)]
    return importlib.import_module(module).main([*extra, *rest])


if __name__ == "__main__":
    main()
    sys.exit(0)
