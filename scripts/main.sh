#!/usr/bin/env bash
# Run every scenario of the twin; results go to out/scenarios.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/setup_venv.sh
.venv/bin/polibot-sim static
.venv/bin/polibot-sim scenario --all --out out/scenarios "$@"
