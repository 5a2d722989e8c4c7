#!/usr/bin/env bash
# Runs every benchmark in turn, one core each where the benchmark pins itself, and keeps the
# printed tables under benchmarks/results/ for BENCHMARKS.md. Run on a quiet machine:
#   bash benchmarks/run_all.sh [path/to/thesis/continuous_puck_stack.py]
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
out=benchmarks/results
mkdir -p "$out"
export OMP_NUM_THREADS=1 MUJOCO_GL=${MUJOCO_GL:-egl}
original=()
[ $# -ge 1 ] && original=(--original "$1")
run() { local name=$1; shift; echo "== $name: $*"; "$@" 2>&1 | grep -v -i "warn" | tee "$out/$name.txt"; }
run env_throughput taskset -c 0 "$PY" benchmarks/env_throughput.py --steps 50000 "${original[@]}"
run skills taskset -c 0 "$PY" -m benchmarks.skills --pairs 40
run projection taskset -c 0 "$PY" benchmarks/projection.py --threads 1
run abstraction taskset -c 0 "$PY" benchmarks/abstraction.py
run dqn "$PY" -m benchmarks.dqn --json "$out/dqn.json"
