#!/usr/bin/env bash
# Runs benchmark commands side by side so that their compiles overlap on the host, while each one times its device
# work alone: the scripts hold the lock file $BENCH_DEVICE_LOCK (benchmarks.common.device_turn) while timing.
# Usage: benchmarks/parallel.sh LOGDIR 'CMD' ['CMD' ...]   (each command's output: LOGDIR/N.log, printed at the end)
set -u
logdir=$1
shift
mkdir -p "$logdir"
export BENCH_DEVICE_LOCK="$logdir/device.lock" XLA_PYTHON_CLIENT_PREALLOCATE=false
trap 'kill $(jobs -p) 2>/dev/null' TERM INT
i=0
for cmd in "$@"; do
  i=$((i + 1))
  (echo "\$ $cmd   # started $(date +%T)"; bash -c "$cmd"; echo "# exit $? at $(date +%T)") >"$logdir/$i.log" 2>&1 &
done
wait
for j in $(seq 1 "$i"); do cat "$logdir/$j.log"; echo; done
