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
# shellcheck source=scripts/session-common.sh
. scripts/session-common.sh
prepare_session
out=out/drive
mkdir -p "$out"
start_vehicle_and_relay "${DRIVE_VEHICLE_PORT:-7447}" "${DRIVE_RELAY_PORT:-7448}" "$out/vehicle.mcap"
status=0
"$bin/operator-station" --mode "$mode" --connect "tcp/127.0.0.1:${DRIVE_RELAY_PORT:-7448}" \
  --record "$out/station.mcap" "$@" || status=$?
stop_session
trap - EXIT
echo "drive: recordings in $out/: vehicle.mcap and station.mcap"
exit $status
