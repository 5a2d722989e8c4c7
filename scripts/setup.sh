#!/usr/bin/env bash
# Creates the virtual environment and installs the project with its test extras. Installs the
# Debian libraries MuJoCo's headless EGL/OSMesa renderers need when they are missing.
set -euo pipefail
venv="${1:-.venv}"

need=()
for pkg in libegl1 libgl1 libgl1-mesa-dri libosmesa6 libglfw3; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}"
  else
    echo "warning: missing Debian packages ${need[*]}; install them for headless rendering" >&2
  fi
fi

[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/python" -m pip install -q --upgrade pip
# The CPU build of torch 2.13.0 is what this project pins for CPU-only machines.
"$venv/bin/python" -m pip install -q "torch==2.13.0" || "$venv/bin/python" -m pip install -q torch
"$venv/bin/python" -m pip install -q -e ".[dev]"
