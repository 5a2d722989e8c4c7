"""Rewrites the README's generated results tables from the published reports in benchmarks/results.

    python -m scripts.readme_results           # rewrite README.md's generated blocks
    python -m scripts.readme_results --check   # exit 1, naming the stale blocks, if they differ

Only what lies between a block's ``<!-- BEGIN GENERATED: NAME ... -->`` and ``<!-- END GENERATED:
NAME -->`` markers changes (:mod:`experiments.report.readme`). Publishing a report into
benchmarks/results refreshes the README by itself; this command is for a README edited by hand or
reports copied in. It reads files only, so it takes no ``--seed``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from experiments.report.readme import README, RESULTS_DIR, ReadmeBlockError, regenerate
from experiments.results import atomic_write


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--readme", type=Path, default=README, help="the README to rewrite")
    parser.add_argument("--results", type=Path, default=RESULTS_DIR, help="the folder of published reports")
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if a block is stale")
    args = parser.parse_args(argv)
    if not args.readme.is_file():
        print(f"error: no README at {args.readme}", file=sys.stderr)
        return 2
    text = args.readme.read_text()
    try:
        new, stale = regenerate(text, args.results)
    except ReadmeBlockError as err:
        print(f"error: {args.readme}: {err}", file=sys.stderr)
        return 2
    if args.check:
        if stale:
            print(f"{args.readme}: stale generated blocks: {', '.join(stale)} (run python -m scripts.readme_results)",
                  file=sys.stderr)
            return 1
        print(f"{args.readme}: every generated block matches {args.results}")
        return 0
    if new != text:
        atomic_write(args.readme, new.encode())
    print(f"{args.readme}: rewrote {', '.join(stale)}" if stale else f"{args.readme}: already up to date")
    return 0


if __name__ == "__main__":
    sys.exit(main())
