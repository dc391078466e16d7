#!/usr/bin/env bash
# Browser end-to-end tests of the web editor: setup, build the service, run the tests (they start
# the service on a free loopback port with the committed bundle and stop it). The last line is
# `N passed, N failed`; the exit status is non-zero on any failure. Screenshots: tests/artifacts/.
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
cd "$root"
mkdir -p tests/artifacts

if ! bash "$here/setup.sh"; then
  echo "setup failed"
  echo "0 passed, 1 failed"
  exit 1
fi
bundle=${FACEDIT_BUNDLE:-$root/models/default}
if [ ! -f "$bundle/bundle.json" ]; then
  echo "no bundle at $bundle (models/default is written by the training)"
  echo "0 passed, 1 failed"
  exit 1
fi
if [ -z "${BASE_URL:-}" ] && ! cargo build --release -p facedit-service --bin facedit-service; then
  echo "cargo build failed"
  echo "0 passed, 1 failed"
  exit 1
fi
# A virtual display for headed Firefox (its headless mode has no WebGL here); Chromium stays headless.
xvfb_pid=""
if [ -z "${FIREFOX_DISPLAY:-}" ] && [ -x /usr/bin/Xvfb ]; then
  for n in $(seq 90 99); do
    [ -e "/tmp/.X11-unix/X$n" ] || [ -e "/tmp/.X$n-lock" ] && continue
    Xvfb ":$n" -screen 0 1440x960x24 -nolisten tcp >/dev/null 2>&1 &
    xvfb_pid=$!
    sleep 1
    if kill -0 "$xvfb_pid" 2>/dev/null; then
      export FIREFOX_DISPLAY=":$n"
    else
      echo "note: Xvfb did not start on :$n; Firefox runs headless (no WebGL, no 3-D face check)"
      xvfb_pid=""
    fi
    break
  done
fi
log=$(mktemp)
FACEDIT_BUNDLE=$bundle node "$here/e2e.mjs" 2>&1 | tee "$log"
status=${PIPESTATUS[0]}
[ -n "$xvfb_pid" ] && kill "$xvfb_pid" 2>/dev/null
# A crash before the summary (a syntax error, say) still ends with the summary line.
if ! tail -n 1 "$log" | grep -Eq '^[0-9]+ passed, [0-9]+ failed$'; then
  echo "0 passed, 1 failed"
  status=1
fi
rm -f "$log"
exit "$status"
