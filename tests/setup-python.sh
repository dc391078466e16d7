#!/usr/bin/env bash
# Creates (once) the Python environment every Python test and the training CLI use, and prints its
# interpreter path on stdout. The environment lives outside the repo so that fresh clones (CI)
# reuse it: FACEDIT_VENV overrides the location. Re-installs only when the requirements change.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
venv=${FACEDIT_VENV:-$HOME/.cache/facedit/venv}
stamp="$venv/.facedit-requirements"
want=$(cat "$root/models/pyproject.toml" "$root/tests/requirements-deploy.txt" | sha256sum | cut -d' ' -f1)

if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv" >&2
fi
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  # PyPI's torch wheel for Linux also pulls the CUDA runtime wheels; it runs on CPU without a GPU.
  "$venv/bin/pip" install --quiet --upgrade pip >&2
  "$venv/bin/pip" install --quiet -e "$root/models[test]" -r "$root/tests/requirements-deploy.txt" >&2
  echo "$want" > "$stamp"
fi
echo "$venv/bin/python"
