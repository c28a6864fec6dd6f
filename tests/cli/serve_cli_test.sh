#!/usr/bin/env bash
# The server through the binary: goat serve on a free port, /healthz, goat agents play (lockstep
# and real time, recorded), goat render of the replay, bad flags, SIGTERM shutdown.
set -uo pipefail
goat="$1"
work="$(mktemp -d)"
trap 'kill $pid 2>/dev/null; rm -rf "$work"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }

http_get() {  # http_get PORT PATH -> body (bash /dev/tcp, no curl needed)
  exec 3<>"/dev/tcp/127.0.0.1/$1" || return 1
  printf 'GET %s HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n' "$2" >&3
  cat <&3
  exec 3<&-
}

# Bot games are recorded here (the default records only games with a person in them); the bot
# token is made by the server and read from its file by goat agents play.
printf '{"record_bot_games": true, "bot_token_file": "%s/bot_token"}\n' "$work" > "$work/config.json"
"$goat" serve --port 0 --config "$work/config.json" --replays "$work/replays" 2> "$work/log" &
pid=$!
port=""
for _ in $(seq 100); do
  port="$(sed -n 's|.*listening on http://127.0.0.1:\([0-9]*\)/.*|\1|p' "$work/log")"
  [ -n "$port" ] && break
  sleep 0.1
done
[ -n "$port" ] || fail "server did not start: $(cat "$work/log")"

health="$(http_get "$port" /healthz)"
[[ "$health" == *"200 OK"* && "$health" == *'"status":"ok"'* ]] || fail "healthz: $health"
[[ "$(stat -c %a "$work/bot_token")" == 600 ]] || fail "bot token file is not private"
tok=(--token-file "$work/bot_token")
lobby="$(http_get "$port" /api/lobby)"
[[ "$lobby" == *counter_circuit_o_1order* && "$lobby" == *diverse_counter_circuit_6x5* && "$lobby" == *greedy* ]] \
  || fail "lobby offers: $lobby"
page="$(http_get "$port" /)"
[[ "$page" == *"<title>goat-overcooked</title>"* ]] || fail "landing page"
[[ "$(http_get "$port" /static/../CMakeLists.txt)" == *"400 Bad Request"* ]] || fail "path traversal not refused"

url="ws://127.0.0.1:$port/ws"
err="$("$goat" agents play --server "$url" --token-file /nonexistent --lockstep 2>&1)"; rc=$?
[[ $rc == 2 && "$err" == *unauthorized* ]] || fail "a bot without the token was not refused: rc=$rc $err"
out="$("$goat" agents play --server "$url" "${tok[@]}" --agent greedy --partner greedy --layout cramped_room \
       --lockstep --horizon 100 --record --json)" || fail "agents play lockstep"
[[ "$out" == *'"reason":"horizon"'* && "$out" == *'"steps":100'* ]] || fail "lockstep game: $out"
out="$("$goat" agents play --server "$url" "${tok[@]}" --agent random --partner stay --layout diverse_counter_circuit_6x5 \
       --horizon 20 --tick-ms 50 --seat 1 --json)" || fail "agents play real time"
[[ "$out" == *'"seat":1'* && "$out" == *'"steps":20'* ]] || fail "real-time game: $out"

err="$("$goat" agents play --server "$url" "${tok[@]}" --layout nowhere 2>&1)"; rc=$?
[[ $rc == 2 && "$err" == *bad_layout* ]] || fail "bad layout: rc=$rc $err"
err="$("$goat" agents play --server "$url" "${tok[@]}" --partner /etc/passwd 2>&1)"; rc=$?
[[ $rc == 2 && "$err" == *bad_agent* ]] || fail "bad agent: rc=$rc $err"

kill -TERM $pid
wait $pid; rc=$?
[[ $rc == 0 ]] || fail "server exit status after SIGTERM: $rc"
[[ "$(cat "$work/log")" == *"stopped"* ]] || fail "no clean stop: $(cat "$work/log")"

replay="$(ls "$work"/replays/*.jsonl 2>/dev/null | head -1)"
[ -n "$replay" ] || fail "no replay saved"
[[ "$(wc -l < "$replay")" == 101 ]] || fail "replay has $(wc -l < "$replay") lines, want 100 steps and the end line"
[[ "$(tail -1 "$replay")" == *'"game_over":{"reason":"horizon"'* ]] || fail "replay end: $(tail -1 "$replay")"
grep -q "$(cat "$work/bot_token")" "$work/log" && fail "the bot token is in the log"
# Under the sanitizer build, LeakSanitizer's exit-time scan crashed in a fresh Debian 12 root once
# render had loaded OpenCV's video stack through the drawing plug-in (its worker threads are still
# alive at exit); AddressSanitizer's memory checks stay on, only the leak scan is off for render.
export_render_env() { ASAN_OPTIONS="${ASAN_OPTIONS:+$ASAN_OPTIONS:}detect_leaks=0" "$@"; }
export_render_env "$goat" render --replay "$replay" --out "$work/frames/" 2> "$work/render.log" || fail "render: $(cat "$work/render.log")"
[[ "$(ls "$work/frames" | wc -l)" == 101 ]] || fail "frames: $(ls "$work/frames" | wc -l)"
export_render_env "$goat" render --replay "$replay" --out "$work/game.mp4" 2> "$work/render.log" || fail "render video"
[ -s "$work/game.mp4" ] || [ -s "$work/game.avi" ] || fail "no video written"
export_render_env "$goat" render --replay "$work/none.jsonl" --out "$work/x.mp4" 2>/dev/null; [[ $? == 2 ]] || fail "missing replay not exit 2"
"$goat" serve --port 70000 2>/dev/null; [[ $? == 2 ]] || fail "bad port not exit 2"
echo "serve CLI: all checks passed"
