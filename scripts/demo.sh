#!/usr/bin/env bash
# Sets everything up, builds the workspace and runs the main job.
#
# The main job will be a field-style demo session: vehicle-agent, netem with
# the radio profile (180-550 ms) and a headless operator-station driving
# laps, recorded and summarised (TCT, D2C, SE). The simulated operator and
# the networked binaries are not built yet, so for now it builds everything,
# checks the wire format against Python's protobuf, drives the simulated car
# around the paper's test road with a scripted driver and writes what its
# sensors see, and says what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
# Mesa's Vulkan loader (the camera's software renderer) complains on every
# start when there is no per-user runtime directory, as in CI or over ssh.
if [ -z "${XDG_RUNTIME_DIR:-}" ] || [ ! -d "$XDG_RUNTIME_DIR" ]; then
  XDG_RUNTIME_DIR=$(mktemp -d)
  export XDG_RUNTIME_DIR
fi
cargo build --workspace --locked
cargo test --locked -p protocol --test python_cross_check --quiet
out=out/preview
cargo run --locked --quiet -p vehicle-agent -- sim \
  --road road/roads/ptgc-test-road.toml --seconds 10 --out "$out"
cat <<MSG

demo: the workspace builds, the wire format checks out against an independent
decoder, and $out/ holds 10 s of the simulated car on the paper's test road:
camera/*.png (driver view), bev/*.png (LiDAR bird's-eye view: red non-ground,
green ground), camera.h264 (the encoded video) and trajectory.csv.
The demo session itself is not built yet: it needs the simulated operator
and the networked vehicle-agent / operator-station (open issues; see
ARCHITECTURE.md).
MSG
