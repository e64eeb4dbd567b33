#!/usr/bin/env bash
# Sets everything up, builds the workspace and runs the main job.
#
# The main job will be a field-style demo session: vehicle-agent, netem with
# the radio profile (180-550 ms) and a headless operator-station driving
# laps, recorded and summarised (TCT, D2C, SE). The simulated vehicle and the
# station are not built yet, so for now it builds everything, checks the wire
# format against Python's protobuf, and says what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo build --workspace --locked
cargo test --locked -p protocol --test python_cross_check --quiet
cat <<'MSG'

demo: the workspace builds and the wire format checks out against an independent
decoder. The demo session itself is not built yet: it needs the simulated world
and sensors, the control core and the networked vehicle-agent / operator-station
(open issues; see ARCHITECTURE.md).
MSG
