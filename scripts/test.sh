#!/usr/bin/env bash
# Runs the whole test suite (after making sure the set-up is in place).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
# Mesa's Vulkan loader (the camera's software renderer) complains on every
# start when there is no per-user runtime directory, as in CI or over ssh.
if [ -z "${XDG_RUNTIME_DIR:-}" ] || [ ! -d "$XDG_RUNTIME_DIR" ]; then
  XDG_RUNTIME_DIR=$(mktemp -d)
  export XDG_RUNTIME_DIR
fi
cargo test --workspace --locked "$@"
