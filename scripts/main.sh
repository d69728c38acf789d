#!/usr/bin/env bash
# Main job: validate the twin against the bundled asphalt field bag and write its report
# (out/asphalt_turns/report.html); then the paper's static tests and scenario tables.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/setup_venv.sh
.venv/bin/polibot-sim validate bags/asphalt_turns --report out/asphalt_turns --json out/asphalt_turns/validate.json
.venv/bin/polibot-sim static
.venv/bin/polibot-sim scenario --all --out out/scenarios "$@"
