#!/usr/bin/env bash
# Run the test suite in the repository's .venv (from requirements.lock); extra arguments go to pytest.
#   bash scripts/test.sh            # the whole suite (CI runs this through .ci/run)
#   bash scripts/test.sh --fast     # the inner loop: the tests not marked slow (about 5 minutes here)
#   bash scripts/test.sh test/diagnosis -k slip     # any pytest selection
# The house rules first: ruff check (ruff.toml) must be clean.
# The tests run in POLIBOT_TEST_WORKERS pytest-xdist processes (default 2, this machine's cores; 0: in this
# process), spread test by test, the ROS-graph tests kept on one worker (xdist_group "ros", --dist loadgroup).
# One simulation cache serves the whole run (test/conftest.py).
# POLIBOT_UNLOCKED=1 runs it against the newest releases setup.py allows instead (.venv-unlocked).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
tier=()
if [ "${1:-}" = "--fast" ]; then
    shift
    tier=(-m "not slow")
fi
source scripts/setup_venv.sh
"${POLIBOT_PY}" -m ruff check --quiet .
echo "ruff check: clean (ruff.toml)"
workers="${POLIBOT_TEST_WORKERS:-2}"
xdist=()
if [ "${workers}" != "0" ]; then
    xdist=(-n "${workers}" --dist loadgroup)
fi
paths=(test)  # the whole tree, unless the arguments name test paths of their own
for a in "$@"; do
    if [[ "${a}" != -* && -e "${a%%::*}" ]]; then
        paths=()
    fi
done
"${POLIBOT_PY}" -m pytest -q "${xdist[@]}" "${tier[@]}" "${paths[@]}" "$@"
