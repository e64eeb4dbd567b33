#!/usr/bin/env bash
# A subset of the paper's study through the real binaries: for each
# participant, delay and framework, vehicle-agent (camera off: the simulated
# operator drives by the state, and two cores are not enough for the camera
# besides three programs), netem in front of it with a preset, and a headless
# operator-station that drives one lap. Every lap becomes a row of
# out/network-study/runs.csv (the study's format), and `ptgc-lab compare`
# prints it beside the same cells run lock-step.
#
#   scripts/network-study.sh                      P1 P5 × 400, 800 ms, radio × DC, PTGC
#   NET_PARTICIPANTS="P2 P7" NET_DELAYS="rtt-600 radio" NET_REPETITIONS=2 scripts/network-study.sh
set -euo pipefail
cd "$(dirname "$0")/.."
participants=${NET_PARTICIPANTS:-P1 P5}
delays=${NET_DELAYS:-rtt-400 rtt-800 radio}
repetitions=${NET_REPETITIONS:-1}
out=${NET_OUT:-out/network-study}
vehicle_port=${NET_VEHICLE_PORT:-7457}
relay_port=${NET_RELAY_PORT:-7458}

# The same build as the demo's, so nothing is rebuilt after it.
cargo build --workspace --locked
bin=${CARGO_TARGET_DIR:-target}/debug
mkdir -p "$out"
csv=$out/runs.csv
echo "participant,control,predictor,delay_ms,repetition,tct_s,d2c_m2,se_deg,valid" >"$csv"

pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  wait 2>/dev/null || true
  pids=()
}
trap cleanup EXIT

for participant in $participants; do
  for preset in $delays; do
    case "$preset" in
      rtt-*) delay=${preset#rtt-} ;;
      radio) delay=radio ;;
      *) echo "network-study: unknown delay preset $preset (rtt-N or radio)" >&2; exit 2 ;;
    esac
    for mode in dc ptgc; do
      for repetition in $(seq 0 $((repetitions - 1))); do
        log=$out/$participant-$preset-$mode-$repetition.log
        "$bin/vehicle-agent" run --no-camera --predictor ctra --listen "tcp/127.0.0.1:$vehicle_port" >"$log.vehicle" 2>&1 &
        pids+=($!)
        "$bin/netem" --link "study@tcp/127.0.0.1:$relay_port=127.0.0.1:$vehicle_port" --preset "$preset" \
          --seed $((repetition + 1)) >"$log.netem" 2>&1 &
        pids+=($!)
        "$bin/operator-station" --headless --quiet --operator "$participant" --mode "$mode" --laps 1 \
          --seed $((repetition + 1)) --connect "tcp/127.0.0.1:$relay_port" >"$log" 2>&1 || true
        cleanup
        # "  lap 1: TCT 75.1 s, D2C 301.2 m², SE 2.61°, mean speed … (invalid: …)"
        row=$(sed -n 's/^  lap 1: TCT \([0-9.]*\) s, D2C \([0-9.]*\) m², SE \([0-9.]*\)°.*/\1,\2,\3/p' "$log")
        if [ -z "$row" ]; then
          row="NaN,NaN,NaN"
          valid=false
        elif grep -q "^  lap 1:.*(invalid:" "$log"; then
          valid=false
        else
          valid=true
        fi
        predictor=""
        if [ "$mode" = ptgc ]; then predictor=ctra; fi
        echo "$participant,$mode,$predictor,$delay,$((repetition + 1)),$row,$valid" >>"$csv"
        echo "network-study: $participant $preset $mode #$repetition: $row valid=$valid"
      done
    done
  done
done
trap - EXIT
"$bin/ptgc-lab" compare "$csv" --repetitions 3 | tee "$out/compare.md"
