"""The thesis's experiments at the reported scale, each one command, results published to benchmarks/results.

    python -m scripts.reproduce figure-4-5 [grid-search flags]   # thesis Figure 4.5 (runs/figure_4_5)
    python -m scripts.reproduce figure-4-5 --full                 # the thesis scale
    python -m scripts.reproduce table-4-1 [transfer-table flags]  # thesis Table 4.1 (runs/table_4_1)
    python -m scripts.reproduce figure-4-2                        # thesis Figure 4.2, 4 x 4 grid world

``figure-4-5`` is :mod:`scripts.grid_search` at its reported defaults with ``--out
runs/figure_4_5`` and ``--publish figure_4_5`` (``benchmarks/results/figure_4_5.json`` and
``.png``); ``table-4-1`` is :mod:`scripts.transfer_table` with ``--out runs/table_4_1`` and
``--publish table_4_1``. Both are resumable, so an interrupted run continues where it stopped,
and every flag of the underlying command passes through (``--workers``, ``--ray-address``, ...).
"""

from __future__ import annotations

import sys

EXPERIMENTS = {
    "figure-4-5": ("scripts.grid_search", ["--out", "runs/figure_4_5", "--publish", "figure_4_5"]),
    "table-4-1": ("scripts.transfer_table", ["--out", "runs/table_4_1", "--publish", "table_4_1"]),
    "figure-4-2": ("scripts.transfer_table", [
        "--out", "runs/figure_4_2", "--publish", "figure_4_2", "--grid-size", "4",
        "--rows", "stack2-stack3,stack3-two_stacks4", "--trials", "20",
        "--methods", "options,goal_option,dqn,dqn_shared_weights", "--target-steps", "5000",
        "--source-steps", "5000", "--source-transitions", "5000", "--scripted-fraction", "0",
        "--size-threshold", "0", "--confidence-threshold", "0"]),
}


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
    import importlib

    given = {a.split("=", 1)[0] for a in rest if a.startswith("--")}
    extra: list[str] = []
    for flag, value in zip(defaults[::2], defaults[1::2]):
        if flag not in given:  # a flag given on the command line wins
            extra += [flag, value]
    return importlib.import_module(module).main([*extra, *rest])


if __name__ == "__main__":
    main()
    sys.exit(0)
