#!/usr/bin/env bash
# `make run`: starts everything Rehap has so far on its embedded defaults —
# rehap-sim (the firmware core on a physics model, over TCP on loopback) and
# the gateway (SQLite recording, Zenoh router on tcp/127.0.0.1:7447) — and
# says where to look. Ctrl-C stops both. The webapp joins here when built.
set -euo pipefail
cd "$(dirname "$0")/.."
rehap=.venv/bin/rehap
sim=build/device/rehap-sim
state_dir=${REHAP_STATE_DIR:-var}
mkdir -p "$state_dir"

pids=()
stop() { for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap stop EXIT INT TERM

# The simulator picks a free loopback port and prints "tcp 127.0.0.1:PORT".
"$sim" --tcp 127.0.0.1:0 > "$state_dir/sim.out" 2> "$state_dir/sim.log" &
pids+=($!)
for _ in $(seq 100); do grep -q '^tcp ' "$state_dir/sim.out" 2>/dev/null && break; sleep 0.05; done
address=$(awk '/^tcp /{print $2; exit}' "$state_dir/sim.out")
[ -n "$address" ] || { echo "rehap-sim did not start; see $state_dir/sim.log" >&2; exit 1; }

"$rehap" gateway --serial "socket://$address" --device-id sim1 --db "$state_dir/gateway-sim1.sqlite3" \
  2> "$state_dir/gateway.log" &
pids+=($!)

cat <<TEXT
Rehap is running on embedded defaults (loopback only):
  simulator   rehap-sim on $address (log: $state_dir/sim.log)
  gateway     device "sim1", Zenoh router tcp/127.0.0.1:7447, recording $state_dir/gateway-sim1.sqlite3
              (log: $state_dir/gateway.log)

Where to look:
  .venv/bin/rehap monitor sim1              live state, events and job progress over Zenoh
  gateway/README.md                         the Zenoh API (keys, payloads, a subscriber example)
  .venv/bin/rehap routine check FILE        validate a routine; routines/LANGUAGE.md is the language
  docs/ARCHITECTURE.md                      how the parts fit together
There is no console URL yet: the webapp is not built. Ctrl-C stops everything.
TEXT
wait -n "${pids[@]}"
echo "a part stopped; see the logs in $state_dir/" >&2
