#!/usr/bin/env bash
# A Ray cluster of real nodes on this machine, and a sweep on it, from a clean state:
#   bash benchmarks/cluster.sh                       # head + 1 worker (1 CPU each), a 4-cell sweep; prints sweep.csv
#   NODES=1 bash benchmarks/cluster.sh robots/sweeps/lr.toml --trials 4 --movements 500     # the speed-up, 1 node
#   NODES=2 bash benchmarks/cluster.sh robots/sweeps/lr.toml --trials 4 --movements 500     # ... and 2 nodes
# Each node is `ray start --block` with its own --temp-dir and ports under a fresh directory, in a process group
# of its own; the trap stops both groups (also on failure or Ctrl-C), never Ray processes by name.
# Env: NODES (default 2), PORT (the head's GCS port, default 36379), OUT (default: a fresh directory),
# PY (default .venv/bin/python). Arguments after the sweep file go to `gbtorch sweep`.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
RAY=$(dirname "$PY")/ray
NODES=${NODES:-2}
PORT=${PORT:-36379}
TMP=$(mktemp -d /tmp/gbcluster.XXXX)
OUT=${OUT:-$TMP/out}
export RAY_AUTH_MODE=token RAY_USAGE_STATS_ENABLED=0 OMP_NUM_THREADS=1
PGIDS=()

stop() {
  for g in "${PGIDS[@]}"; do kill -TERM -- "-$g" 2>/dev/null || true; done
  for _ in $(seq 25); do  # 5 s for a graceful stop, then SIGKILL
    alive=0
    for g in "${PGIDS[@]}"; do if ps -eo pgid=,stat= | awk -v g="$g" '$1 == g && $2 !~ /^Z/' | grep -q .; then alive=1; fi; done
    [ $alive = 0 ] && break
    sleep 0.2
  done
  for g in "${PGIDS[@]}"; do kill -KILL -- "-$g" 2>/dev/null || true; done
  rm -rf "$TMP/nodes"
  echo "cluster.sh: stopped ${#PGIDS[@]} node(s)" >&2
}
trap stop EXIT
trap 'exit 130' INT TERM

node() {  # node NAME BASEPORT ARGS...: start one node, wait until it has joined
  local name=$1 b=$2; shift 2
  mkdir -p "$TMP/nodes/$name"
  setsid "$RAY" start --block --node-ip-address=127.0.0.1 --num-cpus=1 --temp-dir="$TMP/nodes/$name" \
    --node-manager-port=$((b + 1)) --object-manager-port=$((b + 2)) --dashboard-agent-listen-port=$((b + 3)) \
    --dashboard-agent-grpc-port=$((b + 4)) --metrics-export-port=$((b + 5)) --runtime-env-agent-port=$((b + 6)) \
    --min-worker-port=$((b + 10)) --max-worker-port=$((b + 59)) --disable-usage-stats "$@" \
    >"$TMP/$name.log" 2>&1 &
  PGIDS+=($!)
  for _ in $(seq 450); do
    grep -q "block forever" "$TMP/$name.log" && return 0
    kill -0 "$!" 2>/dev/null || break
    sleep 0.2
  done
  echo "cluster.sh: ray start ($name) failed; its log:" >&2
  tail -n 20 "$TMP/$name.log" >&2
  exit 1
}

SWEEP=${1:-}
if [ -z "$SWEEP" ]; then  # the 4-cell sweep: 2 presets x 2 learning rates, 2 trials x 300 movements
  SWEEP=$TMP/four.toml
  printf '%s\n' 'name = "four"' 'preset = "planar5"' 'trials = 2' 'movements = 300' 'eval_every = 50' \
    '[grid]' 'preset = ["planar2", "planar5"]' 'babbling.lr = [0.1, 0.5]' >"$SWEEP"
else
  shift
fi

t0=$(date +%s.%N)
node head $((PORT + 100)) --head --port="$PORT" --include-dashboard=false --ray-client-server-port=$((PORT + 99))
for i in $(seq 2 "$NODES"); do node "worker$i" $((PORT + 100 * i)) --address="127.0.0.1:$PORT"; done
t1=$(date +%s.%N)
echo "cluster.sh: $NODES node(s) up at 127.0.0.1:$PORT in $(echo "$t1 - $t0" | bc) s" >&2
"$PY" -m gbtorch sweep "$SWEEP" --address "127.0.0.1:$PORT" --out "$OUT" --no-plots "$@" >&2
t2=$(date +%s.%N)
echo "cluster.sh: the sweep took $(echo "$t2 - $t1" | bc) s on $NODES node(s)" >&2
echo "$OUT/sweep.csv"
