#!/usr/bin/env bash
# Runs each cargo-fuzz target of the service for a fixed number of executions (FUZZ_RUNS, default
# 20000) from the committed seeds, and stops at the first crash with its input saved under
# artifacts/<target>/. Installs cargo-fuzz from crates.io when it is missing. The toolchain is
# stable, so RUSTC_BOOTSTRAP=1 lets cargo-fuzz pass its -Z flags.
#
#   service/fuzz/run.sh                      # every target, 20000 runs each
#   FUZZ_RUNS=200000 service/fuzz/run.sh json_bodies
#   FUZZ_SANITIZER=address service/fuzz/run.sh   # ASan (default none: safe Rust, we hunt panics)
#
# New inputs a run finds go to a scratch directory, not into corpus/ (only the generated seeds,
# from gen_seeds.py, are committed). Regression inputs of crashes found so far are replayed first
# from regressions/<target>/.
set -euo pipefail
cd "$(dirname "$0")"
RUNS=${FUZZ_RUNS:-20000}
# FUZZ_KEEP_GOING=1: do not stop at a crash (libFuzzer -fork=1 -ignore_crashes=1), to count
# executions and collect every distinct crash past a known one.
KEEP_GOING=()
[ "${FUZZ_KEEP_GOING:-0}" = 1 ] && KEEP_GOING=(-fork=1 -ignore_crashes=1)
SANITIZER=${FUZZ_SANITIZER:-none}
TARGETS=("$@")
[ ${#TARGETS[@]} -gt 0 ] || TARGETS=(livelink_csv json_bodies ws_message)
export RUSTC_BOOTSTRAP=1

command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
[ -d corpus ] || python3 gen_seeds.py

# -a: debug assertions on, so integer overflow panics and is found too.
cargo fuzz build -O -a --sanitizer "$SANITIZER"
status=0
for target in "${TARGETS[@]}"; do
  bin=target/x86_64-unknown-linux-gnu/release/$target
  if [ -d "regressions/$target" ] && compgen -G "regressions/$target/*" >/dev/null; then
    echo "== $target: replaying regressions/$target"
    "$bin" regressions/$target/* 2>&1 | tail -n 3 || { echo "REGRESSION $target"; status=1; }
  fi
  scratch=$(mktemp -d)
  mkdir -p "artifacts/$target"
  echo "== $target: $RUNS runs"
  if "$bin" "${KEEP_GOING[@]}" -runs="$RUNS" -max_len=65536 -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
      -artifact_prefix="artifacts/$target/" "$scratch" "corpus/$target" 2>&1 | tail -n 12; then
    echo "OK $target"
  else
    echo "CRASH $target (input in artifacts/$target/)"; status=1
  fi
  rm -rf "$scratch"
done
exit $status
