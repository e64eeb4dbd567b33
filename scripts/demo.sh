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
#   PREDICTOR=ctra scripts/demo.sh   PTGC with CTRA instead of the shipped MC
set -euo pipefail
cd "$(dirname "$0")/.."
mode=${1:-ptgc}
case "$mode" in
  ptgc | dc) ;;
  *) echo "usage: scripts/demo.sh [ptgc|dc]" >&2; exit 2 ;;
esac
# shellcheck source=scripts/session-common.sh
. scripts/session-common.sh
prepare_session
out=out/session
mkdir -p "$out"
start_vehicle_and_relay "${DEMO_VEHICLE_PORT:-7447}" "${DEMO_RELAY_PORT:-7448}" "$out/vehicle-$mode.mcap"
status=0
"$bin/operator-station" --headless --operator "${DEMO_OPERATOR:-P1}" --mode "$mode" \
  --laps "${DEMO_LAPS:-1}" --connect "tcp/127.0.0.1:${DEMO_RELAY_PORT:-7448}" --record "$out/station-$mode.mcap" || status=$?
stop_session
trap - EXIT
echo "demo: recordings in $out/: vehicle-$mode.mcap (every message, pose, predicted trajectories, LiDAR) and station-$mode.mcap"
exit $status
