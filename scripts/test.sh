#!/usr/bin/env bash
# Run the test suite in the repository's .venv (from requirements.lock); extra arguments go to pytest.
# The house rules first: ruff check (ruff.toml) must be clean.
# POLIBOT_UNLOCKED=1 runs it against the newest releases setup.py allows instead (.venv-unlocked).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/setup_venv.sh
"${POLIBOT_PY}" -m ruff check --quiet .
echo "ruff check: clean (ruff.toml)"
"${POLIBOT_PY}" -m pytest -q test "$@"
