# Shared by scripts/demo.sh and scripts/drive.sh (sourced, not run): the
# set-up and build, and a vehicle on loopback with netem's radio profile in
# front of it, stopped when the script exits.

# Sets everything up and builds; `bin` is where the binaries are.
prepare_session() {
  scripts/setup.sh
  # Mesa's Vulkan loader (the camera's software renderer) complains on every
  # start when there is no per-user runtime directory, as over ssh.
  if [ -z "${XDG_RUNTIME_DIR:-}" ] || [ ! -d "$XDG_RUNTIME_DIR" ]; then
    XDG_RUNTIME_DIR=$(mktemp -d)
    export XDG_RUNTIME_DIR
  fi
  cargo build --workspace --locked
  bin=${CARGO_TARGET_DIR:-target}/debug
}

pids=()
stop_session() {
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
}

# start_vehicle_and_relay VEHICLE_PORT RELAY_PORT RECORDING: vehicle-agent on
# tcp/127.0.0.1:VEHICLE_PORT recording to RECORDING, netem's radio profile on
# RELAY_PORT in front of it; PTGC's predictor is $PREDICTOR (default: the
# shipped MC).
start_vehicle_and_relay() {
  trap stop_session EXIT
  "$bin/vehicle-agent" run --listen "tcp/127.0.0.1:$1" --record "$3" --predictor "${PREDICTOR:-mc}" &
  pids+=($!)
  "$bin/netem" --link "radio@tcp/127.0.0.1:$2=127.0.0.1:$1" --preset radio &
  pids+=($!)
}
