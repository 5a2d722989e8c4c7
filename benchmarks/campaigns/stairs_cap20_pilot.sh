#!/usr/bin/env bash
# The stairs cap-20 pilot (issue 17): the ungated column's chosen stairs cell (T_a 200, T_c 0.9) with
# OPI's block cap raised from 10 to 20, on seed 2 (a reported seed, measured: 6.6 against 4.0 at cap 10)
# and on the selection seed 100, which decides whether the whole column is worth its cost (~12 core-h).
# Resumes from the checkpoints in its --out folder; run from the repository root:
#     nohup benchmarks/campaigns/stairs_cap20_pilot.sh > runs/cap20.log 2>&1 &
set -euo pipefail
for SEED in 2 100; do
    .venv/bin/python -m scripts.reproduce figure-4-5 --preset settled-g --min-block-areas 8 \
        --acting-confidence-rule original --extra-policies proportional/ours --agreement-states 200 \
        --workers 1 --no-progress --max-blocks 20 \
        --out benchmarks/results/figure_4_5_ungated_cap20 \
        --reuse-from benchmarks/results/figure_4_5_scripted_epsilon \
        --only "cell/Stairs-v0/s$SEED/ta200/tc0.9/*"
done
