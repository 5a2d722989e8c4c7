"""Figure 4.5 across variants: per task, the variant and cell chosen on the selection seed.

    python -m scripts.figure_4_5_variants \\
        scripted_epsilon_0.2=benchmarks/results/figure_4_5_scripted_epsilon.json \\
        context=benchmarks/results/figure_4_5_context.json --publish figure_4_5_beyond

Each NAME=REPORT is a Figure 4.5 campaign's published report (``--report-only --publish NAME``
rebuilds one from its records); the first named wins ties. Writes ``benchmarks/results/NAME.json``
and ``.png`` (``--publish-dir`` elsewhere) and prints one line per task
(:mod:`experiments.report.variants`). Reads reports only: nothing random, nothing trained.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from experiments.campaign import CampaignError
from experiments.report import publish
from experiments.report.variants import choose_variants, plot, text_lines
from scripts._cli import cli_errors


def parse_reports(items: list[str]) -> dict[str, dict]:
    """``NAME=PATH`` items -> name -> the report at PATH (each bad item named)."""
    reports: dict[str, dict] = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise CampaignError(f"expected NAME=REPORT.json, got {item!r}")
        if name in reports:
            raise CampaignError(f"variant {name!r} is named twice")
        if not Path(path).is_file():
            raise CampaignError(f"report {path!r} of variant {name!r} does not exist")
        doc = json.loads(Path(path).read_text())
        if "tasks" not in doc or "config" not in doc:
            raise CampaignError(f"{path!r} is not a Figure 4.5 report (no tasks / config)")
        reports[name] = doc
    return reports


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("reports", nargs="+", metavar="NAME=REPORT", help="a variant's Figure 4.5 report")
    parser.add_argument("--min-block-area", type=int, default=1, help="projection column to choose in")
    parser.add_argument("--publish", default="figure_4_5_variants", help="stem of the JSON / PNG written")
    parser.add_argument("--publish-dir", type=Path, default=Path("benchmarks/results"))
    args = parser.parse_args(argv)
    with cli_errors():
        reports = parse_reports(args.reports)
        doc = choose_variants(reports, args.min_block_area)
        doc["reports"] = dict(item.partition("=")[::2] for item in args.reports)
        stem = args.publish_dir / args.publish
        publish([stem], doc, lambda path: plot(doc, path))
        for line in text_lines(doc):
            print(line)
        print(f"wrote {stem}.json and .png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
