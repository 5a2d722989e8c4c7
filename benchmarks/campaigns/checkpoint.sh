#!/usr/bin/env bash
# Commit the campaigns' records as they stand (a session's checkpoint, at least every 30 minutes while
# a queue runs). Run from anywhere in the checkout:   benchmarks/campaigns/checkpoint.sh ["message"]
# It rewrites the README's generated results tables from the published reports first, so the commit
# never holds a report and a README that disagree (tests/test_readme_results.py would fail), then
# commits benchmarks/results (g's fit-progress files included: they are gitignored so that a test
# run never adds them, and a checkpoint must) and README.md.
set -euo pipefail
cd "$(dirname "$0")/../.."
.venv/bin/python -m scripts.readme_results
git add -A benchmarks/results README.md
shopt -s nullglob
fits=(benchmarks/results/*/checkpoints/*.opi.fit-*)
if [ ${#fits[@]} -gt 0 ]; then git add -f "${fits[@]}"; fi
if git diff --cached --quiet; then
    echo "checkpoint: nothing new to commit"
    exit 0
fi
git commit -q -m "${1:-Checkpoint: campaign progress}"
git log --oneline -1
