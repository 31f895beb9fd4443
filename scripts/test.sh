#!/usr/bin/env bash
# The whole test suite: makes sure the simulation venv exists, then runs every test of
# the workspace. DART tests skip without dartpy unless TOG_REQUIRE_DART=1 (CI sets it).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup-python.sh
cargo test --workspace "$@"
