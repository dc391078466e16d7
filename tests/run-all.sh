#!/usr/bin/env bash
# Runs every test of facedit: Rust (unit, router, end-to-end on a real port, then clippy and the
# docs' links), Python (models/ and the deployment checks) and the browser tests of the web editor.
# Every suite runs even when an earlier one fails; the exit status is non-zero if any failed.
set -uo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
export FACEDIT_DATA=${FACEDIT_DATA:-$root/../shared/data}

failed=()
suite() {
  local name=$1; shift
  echo "=== $name: $*"
  if "$@"; then echo "=== $name: ok"; else echo "=== $name: FAILED"; failed+=("$name"); fi
}

py=$(bash tests/setup-python.sh) || { echo "python setup failed"; exit 1; }
suite rust cargo test --release --workspace --no-fail-fast
# Lints: clippy on every target, and the docs' links (a link to a private item is a warning).
suite lint bash -c 'cargo clippy --workspace --all-targets --quiet -- -D warnings && RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --quiet'
suite python "$py" -m pytest -q models/tests tests/deploy
suite browser bash tests/browser/run.sh

if [ ${#failed[@]} -gt 0 ]; then
  echo "failed suites: ${failed[*]}"
  exit 1
fi
echo "all suites passed"
