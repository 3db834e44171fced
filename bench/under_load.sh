#!/usr/bin/env bash
# Is the suite green under load? `make test` RUNS times in a row (default 3), each from a
# fresh clone of HEAD (install included, as in CI, with CI=true so that a skip fails too),
# while something else keeps both cores busy:
#
#   LOAD=cpu   (default) one busy-looping process per core, killed when the runs end
#              and in any case after HOG_LIMIT_S seconds (default 3 h);
#   LOAD=suite a second `make test` from another fresh clone, started again whenever it
#              ends, until the measured runs are over.
#
# Prints each run's outcome, duration and load average, and exits non-zero unless every run
# passed. Logs stay in the work folder it prints. Long (3 x 5-25 min): run it on a machine
# with nothing else going on (the load it measures is its own).
#
#   bench/under_load.sh            # 3 runs beside a CPU hog
#   LOAD=suite bench/under_load.sh 3
set -uo pipefail

RUNS=${1:-3}
LOAD=${LOAD:-cpu}
HOG_LIMIT_S=${HOG_LIMIT_S:-10800}
REPO=$(cd "$(dirname "$0")/.." && pwd)
SHARED=$(cd "$REPO/.." && pwd)/shared
WORK=$(mktemp -d /tmp/under-load.XXXXXX)
CORES=$(nproc)

# A clone whose ../shared is the real shared folder, as CI lays it out.
clone() {
    local dir=$WORK/$1
    mkdir -p "$dir"
    [ -d "$SHARED" ] && ln -s "$SHARED" "$dir/shared"
    git clone -q --no-hardlinks "$REPO" "$dir/repo"
    echo "$dir/repo"
}

hogs=()
cleanup() {
    for pid in "${hogs[@]}"; do
        kill -- -"$pid" 2>/dev/null || kill "$pid" 2>/dev/null
    done
}
trap cleanup EXIT INT TERM

echo "work folder $WORK; load: $LOAD on $CORES cores; $RUNS runs of make test (CI=true)"
if [ "$LOAD" = cpu ]; then
    for _ in $(seq "$CORES"); do
        setsid timeout "$HOG_LIMIT_S" python3 -c 'while True: pass' &
        hogs+=($!)
    done
elif [ "$LOAD" = suite ]; then
    second=$(clone second)
    setsid bash -c "cd '$second' && while true; do CI=true make test >> '$WORK/second.log' 2>&1; \
        echo \"second suite ended: \$?\" >> '$WORK/second.log'; done" &
    hogs+=($!)
else
    echo "LOAD must be cpu or suite" >&2
    exit 2
fi

passed=0
for i in $(seq "$RUNS"); do
    dir=$(clone "run$i")
    before=$(cut -d' ' -f1-3 /proc/loadavg)
    start=$(date +%s)
    (cd "$dir" && CI=true make test) > "$WORK/run$i.log" 2>&1
    rc=$?
    seconds=$(( $(date +%s) - start ))
    after=$(cut -d' ' -f1-3 /proc/loadavg)
    summary=$(grep -E "^=+ .*(passed|failed|error).* in " "$WORK/run$i.log" | tail -1)
    if [ $rc -eq 0 ]; then
        outcome=PASS
        passed=$((passed + 1))
    else
        outcome="FAIL (exit $rc)"
    fi
    printf 'run %d: %s in %d s (%d min %02d s); load %s -> %s; %s\n' "$i" "$outcome" \
        "$seconds" $((seconds / 60)) $((seconds % 60)) "$before" "$after" "$summary"
done
echo "$passed of $RUNS runs passed under LOAD=$LOAD (logs in $WORK)"
[ "$passed" -eq "$RUNS" ]
