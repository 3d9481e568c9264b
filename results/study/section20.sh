#!/usr/bin/env bash
# Section 20's 48 DDPG runs (the plan in README.md, section 20), two at a time, resumable: a run
# whose folder exists is skipped. Usage: bash results/study/section20.sh [RUNS] (default
# results/study/runs); KIT=folder of another checkout trains with that copy of the code;
# TWIN=SETTING trains DDPG_TWIN with the chosen setting instead (runs/ddpg20twin-SETTING-eE-sS).
set -euo pipefail
HERE=$(cd "$(dirname "$0")/../.." && pwd)
KIT=${KIT:-$HERE}
RUNS=${1:-$HERE/results/study/runs}
PY=${PYTHON:-$HERE/.venv/bin/python}
declare -A SETTING=([grid]="" [tau0.001]="--tau 0.001" [sigma0.1]="--ou-sigma 0.1" [sigma0.4]="--ou-sigma 0.4"
                    [ups1]="--updates-per-step 1" [ups4]="--updates-per-step 4" [rs0.001]="--reward-scale 0.001"
                    [ls50k]="--learning-starts 50000")
NAMES="grid tau0.001 sigma0.1 sigma0.4 ups1 ups4 rs0.001 ls50k" VARIANT=DDPG PREFIX=ddpg20
if [ -n "${TWIN:-}" ]; then
    [ -n "${SETTING[$TWIN]+set}" ] || { echo "section20.sh: TWIN must be one of: $NAMES" >&2; exit 2; }
    NAMES=$TWIN VARIANT=DDPG_TWIN PREFIX=ddpg20twin
fi
for seed in 0 1 2; do
    for env in 1 3; do
        for name in $NAMES; do
            out=$RUNS/$PREFIX-$name-e$env-s$seed
            [ -e "$out" ] && continue
            echo "$PY $KIT/ippo.py train --no-progress --variant $VARIANT --env $env --seed $seed --steps 500000" \
                 "--episodes 10000000 --eval-every 25000 --select-seed 2027 --planner-resolution 0 ${SETTING[$name]}" \
                 "--out $out"
        done
    done
done | xargs -P 2 -d '\n' -I{} bash -c '{} > /dev/null 2>> "'"$RUNS"'/section20.errors" && echo "done: ${1##* }"' _ {}
