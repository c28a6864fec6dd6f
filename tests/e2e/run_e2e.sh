#!/usr/bin/env bash
# Starts `goat serve` on a free loopback port with a quick test config and runs the browser test.
# Usage: run_e2e.sh GOAT_BINARY OUT_DIR
set -euo pipefail
goat="$1"
out="$2"
here="$(cd "$(dirname "$0")" && pwd)"
mkdir -p "$out"
if [ ! -x /usr/bin/chromium ] && [ -z "${CHROMIUM:-}" ]; then
  echo "e2e: /usr/bin/chromium is missing (Debian package chromium; make test installs it)" >&2
  exit 1
fi
if [ ! -d "$here/node_modules/playwright-core" ]; then
  echo "e2e: playwright-core is missing (run: cd tests/e2e && npm ci; make test does this)" >&2
  exit 1
fi
cat > "$out/server.json" <<JSON
{"tick_ms": 100, "countdown_ms": 1000, "horizon": 600, "replays_dir": "$out/replays",
 "layouts": ["cramped_room", {"name": "counter_circuit_o_1order", "old_dynamics": true}]}
JSON
log="$out/server.log"
"$goat" serve --port 0 --config "$out/server.json" 2> "$log" &
pid=$!
trap 'kill $pid 2>/dev/null || true; wait $pid 2>/dev/null || true' EXIT
port=""
for _ in $(seq 100); do
  port="$(sed -n 's|.*listening on http://127.0.0.1:\([0-9]*\)/.*|\1|p' "$log")"
  [ -n "$port" ] && break
  sleep 0.1
done
[ -n "$port" ] || { echo "e2e: server did not start" >&2; cat "$log" >&2; exit 1; }
node "$here/play_test.mjs" "http://127.0.0.1:$port" "$out"
