#!/usr/bin/env bash
# The whole test suite: makes sure the simulation venv exists, then runs every test of
# the workspace (release profile). DART tests skip without dartpy unless TOG_REQUIRE_DART=1 (CI sets it).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup-python.sh
# --release: the network and renderer tests need optimised code, and the build is shared
# with the release examples (one build of the dependencies instead of two).
cargo test --workspace --release "$@"
