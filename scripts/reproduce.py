"""The thesis's experiments at the reported scale, each one command, results published to benchmarks/results.

    python -m scripts.reproduce figure-4-5 [grid-search flags]   # thesis Figure 4.5 (runs/figure_4_5)
    python -m scripts.reproduce figure-4-5 --full                 # the thesis scale
    python -m scripts.reproduce table-4-1 [transfer-table flags]  # thesis Table 4.1 (runs/table_4_1)
    python -m scripts.reproduce figure-4-2                        # thesis Figure 4.2, 4 x 4 grid world
    python -m scripts.reproduce queue FILE --drivers 2            # a committed queue of the above, 2 cores

Each name is a campaign script, a preset of its config and where it writes: ``figure-4-5`` is
:mod:`scripts.grid_search` at its reported defaults with ``--out runs/figure_4_5 --publish
figure_4_5``; ``table-4-1`` is :mod:`scripts.transfer_table` with ``--out runs/table_4_1
--publish table_4_1``; ``figure-4-2`` the same script with the preset ``TableConfig.figure_4_2()``.
All are resumable, and every flag of the underlying script passes through (a flag given here wins).
A run given its own ``--out`` is the user's own run: it writes there and publishes to
``benchmarks/results`` only with an explicit ``--publish NAME`` (or, under the default name, to
an explicit ``--publish-dir DIR``), so a run elsewhere (a report of another ledger, a trial)
never overwrites the reported results. ``queue`` runs a file of such commands in order, by one
or more drivers that share their campaign folders (:mod:`scripts.campaign_queue`).
"""

from __future__ import annotations

import importlib
import sys

from scripts.experiment_names import EXPERIMENTS, resolve  # noqa: F401  (EXPERIMENTS: part of this interface)


def main(argv: list[str] | None = None) -> object:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    name, rest = argv[0], argv[1:]
    if name == "queue":
        from scripts import campaign_queue

        return campaign_queue.main(rest)
    if name not in EXPERIMENTS:
        print(f"error: unknown experiment {name!r}; expected one of {sorted(EXPERIMENTS)} or queue", file=sys.stderr)
        raise SystemExit(2)
    module, full_argv = resolve(name, rest)
    return importlib.import_module(module).main(full_argv)


if __name__ == "__main__":
    result = main()
    sys.exit(result if isinstance(result, int) else 0)  # a queue's status; a campaign's errors exit on their own
