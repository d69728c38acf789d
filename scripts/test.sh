#!/usr/bin/env bash
# Run the test suite in the repository's .venv; extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/setup_venv.sh
.venv/bin/python -m pytest -q test "$@"
