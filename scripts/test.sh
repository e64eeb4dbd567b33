#!/usr/bin/env bash
# Runs the whole test suite (after making sure the set-up is in place).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo test --workspace --locked "$@"
