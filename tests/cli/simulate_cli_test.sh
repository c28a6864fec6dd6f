#!/usr/bin/env bash
# The `goat` binary from the outside: help texts, simulate's output contract and its handling of
# bad input (exit status 2 and a message naming the line or field; never a crash or a hang).
set -uo pipefail
GOAT="$1"
fail=0; passed=0
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT

ok() { passed=$((passed + 1)); }
bad() { echo "FAIL: $*"; fail=$((fail + 1)); }

# expect_error NAME EXPECTED_SUBSTRING STDIN ARGS...
expect_error() {
  local name="$1" want="$2" input="$3"; shift 3
  printf '%b' "$input" | timeout 20 "$GOAT" "$@" >"$tmp/out" 2>"$tmp/err"
  local rc=$?
  if [ $rc -ne 2 ]; then bad "$name: exit $rc, want 2 ($(head -c 200 "$tmp/err"))"; return; fi
  if ! grep -qF -- "$want" "$tmp/err"; then bad "$name: stderr lacks '$want': $(head -c 300 "$tmp/err")"; return; fi
  ok
}

"$GOAT" --help >"$tmp/help" 2>&1 || bad "goat --help failed"
for sub in simulate layouts bench eval agents; do grep -q "$sub" "$tmp/help" || bad "--help does not list $sub"; done
for sub in "simulate" "layouts" "bench env"; do $GOAT $sub --help >/dev/null 2>&1 || bad "goat $sub --help failed"; done
ok

# The contract: one JSON line per step, t counting from the start state's timestep. (Bash pattern
# matching rather than pipes into head/grep -q: with pipefail an early-closing reader can fail the
# writer with SIGPIPE.)
out=$(printf '[0, 4]\n\n[5, 5]\n' | "$GOAT" simulate --layout cramped_room --encodings lossless,featurize)
lines=$(printf '%s\n' "$out" | wc -l)
[ "$lines" = 2 ] || bad "simulate printed $lines lines for 2 actions"
first=${out%%$'\n'*}
[[ $first == '{"t":0,"state":{"players":[{"position":[1,1],"orientation":[0,-1]'* ]] || bad "first record: ${first:0:120}"
[[ $out == *'"featurize":[['* ]] || bad "featurize missing"
[[ $out == *'"lossless":[{"shape":[5,4,26]'* ]] || bad "lossless missing"
ok
start=$(printf '' | "$GOAT" simulate --layout cramped_room --emit-start-state --encodings phi)
[[ $start == *'"start":true'* ]] || bad "--emit-start-state: $start"
ok

expect_error "non-JSON line" "line 2:" '[0, 0]\nnot json\n' simulate --layout cramped_room
expect_error "action out of range" "line 1: action 9 of player 0 is out of range" '[9, 0]\n' simulate --layout cramped_room
expect_error "negative action" "out of range" '[0, -1]\n' simulate --layout cramped_room
expect_error "three actions" "needs 2 actions" '[0, 1, 2]\n' simulate --layout cramped_room
expect_error "float action" "integers" '[0.5, 1]\n' simulate --layout cramped_room
expect_error "object line" "expected a JSON list" '{"a": 1}\n' simulate --layout cramped_room
expect_error "unknown layout" "known layouts:" '' simulate --layout no_such_layout
expect_error "missing layout file" "cannot open layout file" '' simulate --layout /nonexistent/x.layout
expect_error "unknown encoding" "unknown encoding 'pixels'" '' simulate --layout cramped_room --encodings pixels
expect_error "lossless for 1 player" "needs 2 players" '' simulate --layout cramped_room_single --encodings lossless
expect_error "old dynamics refused" "exactly 3 ingredients" '' simulate --layout tutorial_3 --old-dynamics
expect_error "bad horizon" "--horizon must be positive" '' simulate --layout cramped_room --horizon 0
expect_error "past the horizon" "line 3: the episode is done" '[4, 4]\n[4, 4]\n[4, 4]\n' simulate --layout cramped_room --horizon 2
expect_error "missing start file" "cannot open" '' simulate --layout cramped_room --start-state "$tmp/none.json"
echo '{"players": [{"position": [0, 0], "orientation": [0, -1], "held_object": null}, {"position": [3, 1], "orientation": [0, -1], "held_object": null}], "objects": []}' > "$tmp/wall.json"
expect_error "start state off the floor" "state.players[0].position [0, 0] is not a floor cell" '' simulate --layout cramped_room --start-state "$tmp/wall.json"
echo '{"players": [' > "$tmp/trunc.json"
expect_error "truncated start state" "trunc.json:2:1" '' simulate --layout cramped_room --start-state "$tmp/trunc.json"
printf 'this is not a layout' > "$tmp/junk.layout"
expect_error "junk layout file" "junk.layout:1:1" '' simulate --layout "$tmp/junk.layout"
long=$(head -c 100000 /dev/zero | tr '\0' '[')
expect_error "endless line" "line 1: longer than 65536 bytes" "$long" simulate --layout cramped_room
expect_error "unknown flag" "--frobnicate" '' simulate --layout cramped_room --frobnicate
expect_error "bench bad threads" "--threads must be 1..256" '' bench env --threads 0 --seconds 0.01
expect_error "layouts show unknown" "not found" '' layouts show nope

echo "$passed passed, $fail failed"
[ $fail -eq 0 ]
