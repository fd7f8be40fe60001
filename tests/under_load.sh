#!/usr/bin/env bash
# The suite N times in a row (default 5) while two spinning processes keep both cores busy, as on a shared
# machine; each run also checks that it left no process behind. The loaders are stopped at the end, however it
# ends (failure, Ctrl-C, SIGTERM).
#
#   tests/under_load.sh [RUNS] [PYTEST ARGS...]      e.g.  tests/under_load.sh 2 -x -q
set -u
cd "$(dirname "$0")/.."
runs="${1:-5}"
[ $# -gt 0 ] && shift
python="${PYTHON:-python}"

loaders=()
cleanup() {
  for pid in "${loaders[@]}"; do kill "$pid" 2>/dev/null; done
  for pid in "${loaders[@]}"; do wait "$pid" 2>/dev/null; done
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
for _ in 1 2; do
  "$python" -c "while 1: pass" &
  loaders+=($!)
done

# every process a run starts inherits this mark; one still alive after the run is a leftover
tag="under-load-$$"
leftovers() {
  local pids=()
  for env in /proc/[0-9]*/environ; do
    if grep -qsz "^PVTOL_UNDER_LOAD_RUN=$tag$" "$env"; then pids+=("${env//[^0-9]/}"); fi
  done
  echo "${pids[@]}"
}

passed=0
for i in $(seq 1 "$runs"); do
  t0=$(date +%s)
  PVTOL_UNDER_LOAD_RUN="$tag" "$python" -m pytest -p no:cacheprovider "$@"
  rc=$?
  left=""
  for _ in $(seq 1 20); do  # children are told to stop when pytest exits: give them the time to do it
    left=$(leftovers)
    [ -z "$left" ] && break
    sleep 0.5
  done
  if [ -n "$left" ]; then
    echo "under-load run $i: left running: $left"
    ps -o pid,ppid,etime,args -p "${left// /,}"
    rc=${rc/#0/1}
  fi
  echo "under-load run $i/$runs: exit $rc, $(($(date +%s) - t0)) s wall"
  [ "$rc" -eq 0 ] && passed=$((passed + 1))
done
echo "under-load: $passed/$runs runs passed"
[ "$passed" -eq "$runs" ]
