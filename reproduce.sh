#!/usr/bin/env bash
# The kit's main job. For now it does what exists: set up the environment, then draw the
# three paper maps with their energy-optimal paths into results/. Training, evaluation
# and the paper's figures and tables join it as the trainer lands.
set -euo pipefail
cd "$(dirname "$0")"
if [ -z "${VIRTUAL_ENV:-}" ]; then
    [ -x .venv/bin/python ] || python3 -m venv .venv
    .venv/bin/pip install -q -r requirements.txt
    PY=.venv/bin/python
else
    PY=python
fi
mkdir -p results
echo "reproduce.sh: drawing the three maps with their optimal paths (about 10 s)"
for n in 1 2 3; do
    "$PY" env.py --plot "$n" "results/map$n.png"
done
echo "reproduce.sh: training and the paper's figures and tables are not in the kit yet"
