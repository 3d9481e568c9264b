#!/usr/bin/env bash
# bash reproduce.sh [--profile paper|quick|general|confirm|guided|smoke] [--seeds K] [--jobs N] [--runs DIR] [--out DIR] [--force]
#
# The kit's main job: set up a virtual environment (unless one is active, or PYTHON
# names an interpreter), print the plan and its time estimate (from a few seconds of
# training on this machine), train every run of the profile's grid not finished yet
# (N at a time, a line on the whole grid's progress every minute), then write the
# report: Figures 11-17, Tables 1-5 and README.md.
#   paper  the paper's grid with the learning study's budget, 8 seeds (default)
#   quick  the same grid, smaller budget, 1 seed (7-30 minutes on 2 cores)
#   general beyond the paper: trained on maps of a class, tested on 100 held-out test maps
#   confirm the pre-registered confirmatory study (results/confirm/PLAN.md): 48 runs on 1,000 test maps
#   guided  the pre-registered guided comparison (results/guided/PLAN.md): IPPO and PPO learning
#          from the scripted controller, 40 runs on 1,000 test maps and 16 on the other classes
#   smoke  everything end to end in a minute or two (the tests run it)
# The paper and quick grids train held-out seeds from 100 on (the learning study chose
# the settings on seeds 0-9), smoke seed 0; --seeds K trains K seeds from the first.
# Runs go to --runs (default runs/PROFILE), the report to --out (default RUNS/report);
# both are ignored by git. The committed reports are results/ (paper) and results/quick:
# pass --out results (or results/quick) to replace them, and --force if the new report
# would hold fewer runs than the one there.
# The runs of a cell (variant, map) train as populations of up to 8 seeds, one process each
# (ippo.py train --seeds: each member's run is its seed's run alone, number for number).
# Resumable: a finished run (its meta.json exists) is skipped; a run killed midway left
# only a hidden .NAME.partial-* folder, which is removed and redone from the start.
# Ctrl-C (or SIGTERM) stops every run and says how many finished; the next call resumes.
# A finished run trained with other settings (say, before a default changed) stops it
# with the run's name: move such runs away, or pass another --runs folder.
set -euo pipefail
cd "$(dirname "$0")"
PROFILE=paper SEEDS="" JOBS=$(nproc 2>/dev/null || echo 2) RUNS="" OUT="" FORCE=""
while [ $# -gt 0 ]; do
    case "$1" in
        --profile|--seeds|--jobs|--runs|--out)
            [ $# -ge 2 ] || { echo "reproduce.sh: $1 needs a value" >&2; exit 2; }
            case "$1" in --profile) PROFILE=$2;; --seeds) SEEDS=$2;; --jobs) JOBS=$2;; --runs) RUNS=$2;; --out) OUT=$2;; esac
            shift 2;;
        --force) FORCE=--force; shift;;
        -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//'; exit 0;;
        *) echo "reproduce.sh: unknown option $1 (see --help)" >&2; exit 2;;
    esac
done
case "$PROFILE" in paper|quick|general|confirm|guided|smoke) ;; *) echo "reproduce.sh: unknown profile '$PROFILE' (paper, quick, general, confirm, guided or smoke)" >&2; exit 2;; esac
case "$JOBS" in ''|*[!0-9]*|0) echo "reproduce.sh: --jobs must be a whole number >= 1, got '$JOBS'" >&2; exit 2;; esac
[[ ${SEEDS:-1} =~ ^0*[1-9][0-9]*$ ]] || { echo "reproduce.sh: --seeds must be a whole number >= 1, got '$SEEDS'" >&2; exit 2; }
RUNS=${RUNS:-runs/$PROFILE}
OUT=${OUT:-$RUNS/report}
[ ! -e "$RUNS" ] || [ -d "$RUNS" ] || { echo "reproduce.sh: --runs $RUNS is a file, not a folder" >&2; exit 2; }
if [ -n "${PYTHON:-}" ]; then
    PY=$PYTHON
elif [ -n "${VIRTUAL_ENV:-}" ]; then
    PY=python
else
    [ -x .venv/bin/python ] || python3 -m venv .venv
    .venv/bin/pip install -q -r requirements.txt
    PY=.venv/bin/python
fi
# on any exit: none of this script's files left (only the lock's holder has any), nor the
# folders it made for RUNS if they are empty
NEW="" LOCKED="" TOTAL="" CHILD="" WATCH="" XARGS="" REPORTING=""
if [ ! -e "$RUNS" ]; then NEW=$RUNS; while [ ! -e "$(dirname "$NEW")" ]; do NEW=$(dirname "$NEW"); done; fi
cleanup() {
    [ -z "$LOCKED" ] || rm -f "$RUNS/.todo" "$RUNS/.finished" "$RUNS/.lock"
    local d=$RUNS
    [ -z "$NEW" ] || while rmdir "$d" 2>/dev/null && [ "$d" != "$NEW" ]; do d=$(dirname "$d"); done
}
# Ctrl-C, SIGTERM, SIGHUP: stop everything started here (xargs and its runs are a process
# group of their own), wait until it has, then one line; exit 128 + the signal's number
stop() {
    trap '' INT TERM HUP
    [ "$XARGS" != starting ] || XARGS=${!:-}   # the signal came before XARGS=$!
    for pid in $CHILD $WATCH; do kill -TERM "$pid" 2>/dev/null || true; done
    if [ -n "$XARGS" ]; then
        kill -TERM -- "-$XARGS" 2>/dev/null || true
        wait "$XARGS" 2>/dev/null || true
        for _ in $(seq 100); do kill -0 -- "-$XARGS" 2>/dev/null || break; sleep 0.1; done
        kill -KILL -- "-$XARGS" 2>/dev/null || true
    fi
    wait 2>/dev/null || true
    if [ -n "$REPORTING" ]; then
        echo "reproduce.sh: interrupted while writing the report; the next run writes it" >&2
    elif [ -n "$TOTAL" ]; then
        local n=0 line run   # the runs of the plan with their records (a run can end as its counter is stopped)
        while IFS= read -r line; do
            for run in $(line_runs "$line"); do [ ! -f "$run/meta.json" ] || n=$((n + 1)); done
        done < "$RUNS/.todo"
        echo "reproduce.sh: interrupted; $n of $TOTAL runs finished, the rest resume on the next run" >&2
    else
        echo "reproduce.sh: interrupted before any run started" >&2
    fi
    exit "$1"
}
trap cleanup EXIT
trap 'stop 130' INT
trap 'stop 143' TERM
trap 'stop 129' HUP
line_runs() {   # the run folders of a .todo line: its --out with {seed} as each of its --seeds
    local out=${1##* } seeds=${1##*--seeds } s
    out=${out//\'/} seeds=${seeds%% *}
    for s in ${seeds//,/ }; do echo "${out//\{seed\}/$s}"; done
}
child() { "$@" & CHILD=$!; wait "$CHILD"; CHILD=""; }   # in the background: the traps run at once
mkdir -p "$RUNS"
exec 9> "$RUNS/.lock"
flock -n 9 && [ "$RUNS/.lock" -ef /dev/fd/9 ] || { echo "reproduce.sh: another reproduce.sh is working on $RUNS" >&2; exit 1; }
LOCKED=1
rm -rf "$RUNS"/.*.partial-*
SEED_FLAG=${SEEDS:+--seeds $SEEDS}
# the plan (and every path and setting checked) before the first run starts
child "$PY" -m experiments jobs --profile "$PROFILE" $SEED_FLAG --runs "$RUNS" --jobs "$JOBS" --out "$OUT" > "$RUNS/.todo"
TOTAL=$(while IFS= read -r line; do line_runs "$line"; done < "$RUNS/.todo" | wc -l)
POPULATIONS=$(wc -l < "$RUNS/.todo")
echo 0 > "$RUNS/.finished"
run_one() {   # one train command (a population); its output goes to FIRST..LAST.log beside its runs
    local runs first last log k n
    runs=$(line_runs "$1")
    k=$(wc -l <<< "$runs") first=$(head -n 1 <<< "$runs") last=$(tail -n 1 <<< "$runs")
    log=$first.log   # IPPO-e3-s100.log; seeds 100-107 together: IPPO-e3-s100-107.log
    [ "$k" -eq 1 ] || log=$first-${last##*-s}.log
    kill -0 "$SCRIPT" 2>/dev/null || exit 255   # reproduce.sh was killed (SIGKILL): no new run
    if bash -c "$1" > "$log" 2>&1; then
        n=$(flock "$RUNS/.finished" bash -c 'n=$(( $(cat "$1") + $2 )); echo $n > "$1"; echo $n' _ "$RUNS/.finished" "$k")
        echo "[$n of $TOTAL finished] $(tail -n "$k" "$log" | paste -sd ';' | sed 's/;/; /g')"
    else
        echo "FAILED: $first (the end of $log follows)"; tail -n 3 "$log"; return 1
    fi
}
export -f run_one line_runs
SCRIPT=$$
# every run of a map evaluates the same episodes: their lattice optima, planned once, are kept here
export IPPO_OPTIMA_CACHE=${IPPO_OPTIMA_CACHE:-$RUNS/.optima}
export RUNS TOTAL SCRIPT
STATUS=0
if [ "$TOTAL" -gt 0 ]; then
    echo "reproduce.sh: $TOTAL runs in $POPULATIONS populations, $JOBS at a time; each prints its evaluations when it ends (logs: $RUNS/*.log)"
    "$PY" -m experiments watch --todo "$RUNS/.todo" --parent $$ &   # it ends if this script does
    WATCH=$!
    set -m   # xargs and the runs in a process group of their own, for stop
    XARGS=starting
    xargs -P "$JOBS" -d '\n' -n 1 bash -c 'run_one "$1"' _ < "$RUNS/.todo" &
    XARGS=$!
    set +m
    wait "$XARGS" || STATUS=1
    XARGS=""
    kill "$WATCH" 2>/dev/null || true
    wait "$WATCH" 2>/dev/null || true
    WATCH=""
fi
REPORTING=1
child "$PY" -m experiments report --profile "$PROFILE" $SEED_FLAG --runs "$RUNS" --out "$OUT" $FORCE
exit $STATUS
