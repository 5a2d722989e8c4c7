#!/usr/bin/env bash
# Start the thesis campaigns where their committed records left off, on two cores, unless a queue already
# runs (a session's first step; an environment restart may have wiped .venv and runs/). Run from the
# repository root:   benchmarks/campaigns/resume.sh
# Each driver's output goes to runs/thesis.driver<i>.log; stop with kill -TERM on the printed pid.
set -euo pipefail
cd "$(dirname "$0")/../.."
mkdir -p runs
if pgrep -f "scripts.reproduce queue benchmarks/campaigns/thesis.queue --drivers" > /dev/null; then
    echo "the thesis queue already runs: pid $(pgrep -f 'scripts.reproduce queue benchmarks/campaigns/thesis.queue --drivers' | head -1)"
    exit 0
fi
make setup > runs/setup.log 2>&1 || { echo "make setup failed: see runs/setup.log" >&2; exit 1; }
nohup .venv/bin/python -m scripts.reproduce queue benchmarks/campaigns/thesis.queue --drivers 2 --log-dir runs \
    > runs/queue.log 2>&1 &
echo "the thesis queue started: pid $!; its drivers write runs/thesis.driver1.log and runs/thesis.driver2.log"
