#!/usr/bin/env bash
# Main job: validate the twin against the bundled asphalt field bag and write its report
# (out/asphalt_turns/report.html); then the paper's static tests and scenario tables, and
# which unknown of the paper's text moves which table entry.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/setup_venv.sh
"${POLIBOT_PY}" -m polibot_sim validate bags/asphalt_turns --report out/asphalt_turns --json out/asphalt_turns/validate.json
"${POLIBOT_PY}" -m polibot_sim static
"${POLIBOT_PY}" -m polibot_sim scenario --all --out out/scenarios "$@"
"${POLIBOT_PY}" -m polibot_sim scenario --sensitivity --quiet --out out/scenarios/sensitivity
