#!/usr/bin/env bash
# Re-resolve requirements.in in a scratch venv and pin the result in requirements.lock.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
"${PYTHON:-python3}" -m venv "$scratch/venv"
"$scratch/venv/bin/pip" install -q --upgrade pip 'setuptools<80' wheel
"$scratch/venv/bin/pip" install -q -r "$root/requirements.in"
{
  echo "# Pinned by tools/lock_requirements.sh from requirements.in: do not edit by hand."
  "$scratch/venv/bin/pip" inspect | "$scratch/venv/bin/python" "$root/tools/pinned_from_inspect.py"
} > "$root/requirements.lock"
echo "wrote $root/requirements.lock"
