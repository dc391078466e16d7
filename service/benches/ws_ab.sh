#!/usr/bin/env bash
# Alternated WebSocket comparison of service builds: for each round and each build, starts the
# build pinned to core 1 and drives one editing session from core 0 with `facedit-load sweep`
# for four 10-s sweeps on the same server: its first (fresh, binary frames), two more (warm,
# binary), one with JSON frames. Prints each sweep's edit-to-last-window line and the server's
# mean time per edit. The VM's speed drifts between minutes, so compare builds only within the
# rounds of one run.
#
#   service/benches/ws_ab.sh ROUNDS SERVER_BIN [SERVER_BIN ...]
#   e.g. service/benches/ws_ab.sh 2 /tmp/facedit-service-base target/release/facedit-service
#
# Needs `cargo build --release -p facedit-service -p facedit-load` and the committed bundle.
set -euo pipefail
cd "$(dirname "$0")/../.."

rounds=${1:?usage: $0 ROUNDS SERVER_BIN [SERVER_BIN ...]}
shift
[ $# -ge 1 ] || { echo "usage: $0 ROUNDS SERVER_BIN [SERVER_BIN ...]" >&2; exit 2; }
load=target/release/facedit-load
[ -x "$load" ] || { echo "build it first: cargo build --release -p facedit-load" >&2; exit 2; }

pid=
trap '[ -n "$pid" ] && kill "$pid" 2>/dev/null || true' EXIT

for round in $(seq "$rounds"); do
  for bin in "$@"; do
    port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
    taskset -c 1 "$bin" --bind "127.0.0.1:$port" >/dev/null 2>&1 &
    pid=$!
    for _ in $(seq 100); do
      curl -sf "http://127.0.0.1:$port/readyz" >/dev/null && break
      sleep 0.1
    done
    for sweep in fresh warm1 warm2 json; do
      frames=--binary
      [ "$sweep" = json ] && frames=
      out=$(taskset -c 0 "$load" sweep --n 1 --rest 0 $frames --addr "127.0.0.1:$port" --pid "$pid" 2>&1)
      window=$(grep -o 'edit-to-last-window: .*' <<<"$out" | tr -s ' ')
      edit=$(grep -o 'session_edit [0-9]* calls mean [0-9.]* ms' <<<"$out")
      echo "$(date -u +%H:%M:%S) round $round $bin $sweep: $window | $edit"
    done
    kill "$pid"
    wait "$pid" 2>/dev/null || true
    pid=
  done
done
