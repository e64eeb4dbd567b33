#!/usr/bin/env bash
# Sets everything up, builds the workspace and runs the main job.
#
# The main job will be a field-style demo session: vehicle-agent, netem with
# the radio profile (180-550 ms) and a headless operator-station driving
# laps, recorded and summarised (TCT, D2C, SE). The networked binaries are
# not built yet, so for now it builds everything, checks the wire format
# against Python's protobuf, drives the simulated car around the paper's test
# road with a scripted driver and writes what its sensors see, lets a
# simulated operator drive a lap in DC and one in PTGC over the paper's radio
# delay, lock-stepped, and says what is missing.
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
echo
echo "demo: one lap of simulated participant P1 over the paper's radio (180-550 ms round trip), lock-stepped:"
for mode in dc ptgc; do
  cargo run --locked --quiet -p ptgc-lab -- run --participant P1 --mode "$mode" --radio
done
cat <<MSG

demo: the workspace builds, the wire format checks out against an independent
decoder, and $out/ holds 10 s of the simulated car on the paper's test road:
camera/*.png (driver view), bev/*.png (LiDAR bird's-eye view: red non-ground,
green ground), camera.h264 (the encoded video) and trajectory.csv.
The laps above ran the vehicle's and the station's cores with no network.
The networked demo session is not built yet: it needs the networked
vehicle-agent / operator-station and recording (open issues; see
ARCHITECTURE.md).
MSG
