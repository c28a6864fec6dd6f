#!/usr/bin/env bash
# Commands that do not draw must not load OpenCV or FFmpeg (issue: every command paid 0.3 s and
# 70 MiB for them): goat layouts / --help / agents list under LD_DEBUG=libs, and a running
# goat serve's /proc/PID/maps. goat plot and goat eval --heatmap load the drawing plug-in and
# still work; a missing plug-in is a clear error (exit 2).
# Usage: startup_test.sh GOAT
set -uo pipefail
goat="$1"
work="$(mktemp -d)"
pid=""
trap '[[ -n $pid ]] && kill $pid 2>/dev/null; rm -rf "$work"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }
heavy='opencv|avcodec|avformat|swscale|gstreamer|gdal|libgoat_draw'

for args in "layouts" "--help" "agents list"; do
  # shellcheck disable=SC2086
  LD_DEBUG=libs "$goat" $args > /dev/null 2> "$work/ld.txt" < /dev/null || fail "goat $args failed"
  grep -q "calling init" "$work/ld.txt" || fail "LD_DEBUG=libs printed nothing for goat $args"
  if grep -E "$heavy" "$work/ld.txt" | head -3 | grep -q .; then
    fail "goat $args loads drawing libraries: $(grep -E "$heavy" "$work/ld.txt" | head -3)"
  fi
done

cat > "$work/server.json" <<JSON
{"replays_dir": "$work/replays"}
JSON
"$goat" serve --port 0 --config "$work/server.json" 2> "$work/serve.log" &
pid=$!
for _ in $(seq 100); do grep -q "listening on" "$work/serve.log" && break; sleep 0.1; done
grep -q "listening on" "$work/serve.log" || fail "goat serve did not start: $(cat "$work/serve.log")"
maps="$(cat /proc/$pid/maps)"
[[ -n "$maps" ]] || fail "no /proc/$pid/maps"
if grep -E "$heavy" <<<"$maps" | head -1 | grep -q .; then fail "goat serve maps: $(grep -E "$heavy" <<<"$maps" | head -3)"; fi
kill $pid; wait $pid 2>/dev/null; pid=""

# Drawing still works, through the plug-in (which the check above would have seen).
mkdir -p "$work/run"
for i in 1 2 3; do echo "{\"iteration\": $i, \"env_steps\": $((i * 1600)), \"sparse_return\": $((i * 10)), \"entropy\": 1.7}"; done \
  > "$work/run/metrics.jsonl"
LD_DEBUG=libs "$goat" plot "$work/run" --out "$work/curves.png" > /dev/null 2> "$work/ld_plot.txt" || fail "goat plot"
grep -q "libgoat_draw" "$work/ld_plot.txt" || fail "goat plot did not load the plug-in"
grep -q "opencv" "$work/ld_plot.txt" || fail "goat plot did not load OpenCV"
[[ "$(head -c 8 "$work/curves.png" | od -An -tx1 | tr -d ' ')" == 89504e470d0a1a0a ]] || fail "curves.png is not a PNG"
err="$(GOAT_DRAW_PLUGIN="$work/none.so" "$goat" plot "$work/run" --out "$work/c2.png" 2>&1)"; rc=$?
[[ $rc == 2 && "$err" == *"none.so"* && "$err" == *"plug-in"* ]] || fail "missing plug-in: rc=$rc $err"
echo "startup: all checks passed"
