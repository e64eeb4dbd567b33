#!/usr/bin/env bash
# Sets everything up, builds the workspace and runs the main job: a
# field-style demo session on this machine. vehicle-agent (the simulated car
# and its control core) listens on loopback; netem sits in front of it with
# the paper's radio profile (180-550 ms round trip, varying); a headless
# operator-station with simulated participant P1 connects through netem,
# claims control, drives a lap and prints the summary (TCT, D2C, SE, the
# loop delay the vehicle measured). Both sides record the session to MCAP
# files in out/session/ (they open in Foxglove).
#
#   scripts/demo.sh            one lap in PTGC
#   scripts/demo.sh dc         one lap in DC
#   DEMO_LAPS=3 DEMO_OPERATOR=P4 scripts/demo.sh ptgc
set -euo pipefail
cd "$(dirname "$0")/.."
mode=${1:-ptgc}
case "$mode" in
  ptgc | dc) ;;
  *) echo "usage: scripts/demo.sh [ptgc|dc]" >&2; exit 2 ;;
esac
scripts/setup.sh
# Mesa's Vulkan loader (the camera's software renderer) complains on every
# start when there is no per-user runtime directory, as over ssh.
if [ -z "${XDG_RUNTIME_DIR:-}" ] || [ ! -d "$XDG_RUNTIME_DIR" ]; then
  XDG_RUNTIME_DIR=$(mktemp -d)
  export XDG_RUNTIME_DIR
fi
cargo build --workspace --locked
bin=${CARGO_TARGET_DIR:-target}/debug
vehicle_port=${DEMO_VEHICLE_PORT:-7447}
relay_port=${DEMO_RELAY_PORT:-7448}

out=out/session
mkdir -p "$out"
pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
}
trap cleanup EXIT

"$bin/vehicle-agent" run --listen "tcp/127.0.0.1:$vehicle_port" --record "$out/vehicle-$mode.mcap" &
pids+=($!)
"$bin/netem" --link "radio@tcp/127.0.0.1:$relay_port=127.0.0.1:$vehicle_port" --preset radio &
pids+=($!)
status=0
"$bin/operator-station" --headless --operator "${DEMO_OPERATOR:-P1}" --mode "$mode" \
  --laps "${DEMO_LAPS:-1}" --connect "tcp/127.0.0.1:$relay_port" --record "$out/station-$mode.mcap" || status=$?
cleanup
trap - EXIT
echo "demo: recordings in $out/: vehicle-$mode.mcap (every message, pose, predicted trajectories, LiDAR) and station-$mode.mcap"
exit $status
