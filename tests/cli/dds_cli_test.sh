#!/usr/bin/env bash
# Remote agents through the binaries, on loopback and a DDS domain of this test's own: goat serve
# with dds_domain, a goat worker serving greedy, and a bot that plays a real-time game against
# the server's `dds:greedy`; the worker is killed with SIGKILL mid-game and a new one started: the
# game goes on (STAY while no worker answers) and ends after its horizon, and the replay says which
# steps the remote agent answered.
set -uo pipefail
goat="$1"
work="$(mktemp -d)"
pids=()
trap 'for p in "${pids[@]}"; do kill -9 $p 2>/dev/null; done; rm -rf "$work"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }
domain=$(( ($$ % 200) + 1 ))
cat > "$work/config.json" <<JSON
{"dds_domain": $domain, "record_bot_games": true, "bot_token_file": "$work/bot_token",
 "agents": ["greedy", "dds:greedy"], "agent_grace_ms": 40}
JSON
"$goat" worker --domain $domain --agent greedy --name first 2> "$work/worker1.log" &
w1=$!; pids+=($w1)
"$goat" serve --port 0 --config "$work/config.json" --replays "$work/replays" 2> "$work/serve.log" &
pids+=($!)
port=""
for _ in $(seq 100); do
  port="$(sed -n 's|.*listening on http://127.0.0.1:\([0-9]*\)/.*|\1|p' "$work/serve.log")"
  [ -n "$port" ] && break
  sleep 0.1
done
[ -n "$port" ] || fail "server did not start: $(cat "$work/serve.log")"
sleep 1.5  # the worker's first heartbeat
# 300 steps of 50 ms (15 s): the worker dies at ~4 s, a new one comes up at ~7 s.
"$goat" agents play --server "ws://127.0.0.1:$port/ws" --token-file "$work/bot_token" --agent stay \
  --partner dds:greedy --layout cramped_room --horizon 300 --tick-ms 50 --json > "$work/play.json" 2> "$work/play.log" &
player=$!; pids+=($player)
sleep 4
kill -9 $w1
sleep 3
"$goat" worker --domain $domain --agent greedy --name second 2> "$work/worker2.log" &
w2=$!; pids+=($w2)
wait $player || fail "the bot failed: $(cat "$work/play.log")"
grep -q '"reason": *"horizon"' "$work/play.json" || fail "the game did not end at its horizon: $(cat "$work/play.json")"
kill -INT $w2; wait $w2 2>/dev/null
grep -q "requests served" "$work/worker2.log" || fail "second worker: $(cat "$work/worker2.log")"
served2="$(sed -n 's/.*(\([0-9]*\) requests served.*/\1/p' "$work/worker2.log")"
(( served2 > 50 )) || fail "the second worker served only $served2 requests"
replay="$(ls "$work"/replays/*.jsonl | head -1)"
[ -n "$replay" ] || fail "no replay"
steps="$(grep -c '"state"' "$replay")"
(( steps == 300 )) || fail "replay has $steps steps"
misses="$(grep -c '"agent_deadline_missed":true' "$replay")"
(( misses > 10 && misses < 250 )) || fail "deadline misses: $misses of 300 (expected the dead worker's gap only)"
echo "dds cli ok: 300 steps against dds:greedy; the worker was killed and replaced; $misses steps STAY while no worker ran; the second worker served $served2 requests"
