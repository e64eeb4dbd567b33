#!/usr/bin/env bash
# Drive the simulated car yourself: sets everything up, builds the
# workspace, starts vehicle-agent on loopback with netem's radio profile in
# front of it (180-550 ms round trip, varying) and opens the operator
# station's window connected through the relay. Claim control with C (or
# the button), drive with the arrow keys or WASD, Space is the emergency
# stop; a wheel or gamepad works too (see the README). Both sides record to
# out/drive/.
#
#   scripts/drive.sh                 PTGC
#   scripts/drive.sh dc              DC
#   scripts/drive.sh ptgc --input-map wheel.toml    more station flags
#
# It needs a display: a desktop session, or Xvfb for a machine without one
# (`Xvfb :1 -screen 0 1280x800x24 & DISPLAY=:1 scripts/drive.sh`).
set -euo pipefail
cd "$(dirname "$0")/.."
mode=${1:-ptgc}
case "$mode" in
  ptgc | dc) shift || true ;;
  -*) mode=ptgc ;;
  *) echo "usage: scripts/drive.sh [ptgc|dc] [operator-station flags]" >&2; exit 2 ;;
esac
if [ -z "${DISPLAY:-}" ] && [ -z "${WAYLAND_DISPLAY:-}" ]; then
  echo "drive: no display; start one, e.g. 'Xvfb :1 -screen 0 1280x800x24 &' and run with DISPLAY=:1" >&2
  exit 2
fi
scripts/setup.sh
if [ -z "${XDG_RUNTIME_DIR:-}" ] || [ ! -d "$XDG_RUNTIME_DIR" ]; then
  XDG_RUNTIME_DIR=$(mktemp -d)
  export XDG_RUNTIME_DIR
fi
cargo build --workspace --locked
bin=${CARGO_TARGET_DIR:-target}/debug
vehicle_port=${DRIVE_VEHICLE_PORT:-7447}
relay_port=${DRIVE_RELAY_PORT:-7448}

out=out/drive
mkdir -p "$out"
pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
}
trap cleanup EXIT

"$bin/vehicle-agent" run --listen "tcp/127.0.0.1:$vehicle_port" --record "$out/vehicle.mcap" &
pids+=($!)
"$bin/netem" --link "radio@tcp/127.0.0.1:$relay_port=127.0.0.1:$vehicle_port" --preset radio &
pids+=($!)
status=0
"$bin/operator-station" --mode "$mode" --connect "tcp/127.0.0.1:$relay_port" \
  --record "$out/station.mcap" "$@" || status=$?
cleanup
trap - EXIT
echo "drive: recordings in $out/: vehicle.mcap and station.mcap"
exit $status
