#!/usr/bin/env bash
# Set up the original aamas_19 code as a measuring instrument (not part of the project):
# a separate venv with TensorFlow 2.15's compat.v1 and the numpy the TF1 code needs (its replay
# buffer builds ragged object arrays, an error from numpy 1.24 on), and the original's `abstract/`
# package extracted from a git mirror of ondrejbiza/aamas_19.
#   benchmarks/original_dqn/setup.sh MIRROR_GIT_DIR [WORK_DIR]
set -euo pipefail
mirror=${1:?usage: setup.sh MIRROR_GIT_DIR [WORK_DIR]}
work=${2:-runs/original_dqn}
mkdir -p "$work"
python3 -m venv "$work/venv"
"$work/venv/bin/pip" install -q "tensorflow-cpu==2.15.1" "numpy==1.23.5" "matplotlib==3.7.5" \
    "scipy==1.11.4" "scikit-learn==1.3.2" gymnasium
git --git-dir "$mirror" archive HEAD abstract | tar -x -C "$work"
echo "ready: PYTHONPATH=$work:. $work/venv/bin/python -W ignore benchmarks/original_dqn/run.py --out OUT.json"
