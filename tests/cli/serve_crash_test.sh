#!/usr/bin/env bash
# Crash safety of replays through the binary: kill -9 of goat serve mid-game keeps every step
# written so far (at most the step in flight is lost) and the next start recovers it with the end
# reason "interrupted"; kill -9 right after game_over reached the client finds the replay complete
# (game_over is sent only once the file and its folder are fsync'd); leftovers are cleaned up and
# the log says so.
set -uo pipefail
goat="$1"
work="$(mktemp -d)"
pid=""
trap '[ -n "$pid" ] && kill -9 $pid 2>/dev/null; [ -n "${KEEP:-}" ] && cp -r "$work" /tmp/crashdbg; rm -rf "$work"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }
printf '{"record_bot_games": true, "bot_token_file": "%s/bot_token", "log_format": "json"}\n' "$work" > "$work/config.json"
mkdir -p "$work/replays"
: > "$work/replays/.20260101T000000Z_old.jsonl.tmp"   # an older version's leftover

start() {
  "$goat" serve --port 0 --config "$work/config.json" --replays "$work/replays" 2>> "$work/log" &
  pid=$!
  port=""
  for _ in $(seq 100); do
    # One read of the log for both the count and the port (the Nth server's line).
    ports="$(sed -n 's|.*listening on http://127.0.0.1:\([0-9]*\)/.*|\1|p' "$work/log")"
    if [ "$(wc -l <<< "$ports")" -ge "$1" ] && [ -n "$ports" ]; then
      port="$(sed -n "${1}p" <<< "$ports")"
      break
    fi
    sleep 0.1
  done
  [ -n "$port" ] || fail "server did not start: $(cat "$work/log")"
  url="ws://127.0.0.1:$port/ws"
}

start 1
grep -q '"event":"replay_leftover_removed"' "$work/log" || fail "leftover temp file not reported"
[ -e "$work/replays/.20260101T000000Z_old.jsonl.tmp" ] && fail "leftover temp file not removed"

# 1. kill -9 mid-game.
"$goat" agents play --server "$url" --token-file "$work/bot_token" --agent greedy --partner greedy \
  --layout cramped_room --horizon 400 --tick-ms 50 --json > /dev/null 2>&1 &
player=$!
part=""
for _ in $(seq 200); do
  part="$(ls "$work"/replays/*.jsonl.part 2>/dev/null | head -1)"
  [ -n "$part" ] && [ "$(wc -l < "$part")" -ge 60 ] && break
  sleep 0.05
done
[ -n "$part" ] || fail "no replay being written during the game"
seen="$(wc -l < "$part")"
kill -9 $pid; wait $pid 2>/dev/null
wait $player 2>/dev/null
after="$(wc -l < "$part")"
(( after >= seen )) || fail "steps lost: $seen lines seen before kill -9, $after after"
start 2
final="${part%.part}"
[ -e "$part" ] && fail "the .part file was left after restart"
[ -e "$final" ] || fail "the interrupted replay was not recovered: $(ls "$work/replays")"
[[ "$(tail -1 "$final")" == *'"game_over":{"reason":"interrupted"'* ]] || fail "recovered end line: $(tail -1 "$final")"
lines="$(wc -l < "$final")"
(( lines == after + 1 )) || fail "recovered $lines lines from $after"
grep -q '"event":"replay_recovered"' "$work/log" || fail "recovery not in the log"

# 2. kill -9 right after game_over reached the client, three times.
for i in 1 2 3; do
  kill -0 $pid 2>/dev/null || fail "server $i died: $(tail -3 "$work/log")"
  out="$("$goat" agents play --server "$url" --token-file "$work/bot_token" --agent random --partner greedy \
         --layout cramped_room --lockstep --horizon 200 --json 2>&1)" || fail "lockstep game $i: $out"
  kill -9 $pid; wait $pid 2>/dev/null
  game="$(sed -n 's/.*"game_id":"\([^"]*\)".*/\1/p' <<< "$out")"
  f="$(ls "$work"/replays/*"$game".jsonl 2>/dev/null)"
  [ -n "$f" ] || fail "game $i: no durable replay after game_over: $(ls "$work/replays")"
  [[ "$(wc -l < "$f")" == 201 ]] || fail "game $i: $(wc -l < "$f") lines, want 201"
  [[ "$(tail -1 "$f")" == *'"reason":"horizon"'* ]] || fail "game $i end: $(tail -1 "$f")"
  start $((i + 2))
done
kill -TERM $pid; wait $pid
echo "serve crash safety: all checks passed"
