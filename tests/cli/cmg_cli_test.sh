#!/usr/bin/env bash
# goat reproduce cmg: every method of the matrix-game figure runs, results.json has the keys the
# issue names (lower-case methods, expected_reward and se), the heat maps are normalised joint
# distributions over the 64×64 game, and the figures are written.
# Usage: cmg_cli_test.sh GOAT
set -uo pipefail
goat="$1"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }
"$goat" reproduce cmg --seeds 2 --out "$work/cmg" > "$work/out.json" 2> "$work/err" || fail "reproduce cmg: $(tail -3 "$work/err")"
python3 - "$work/cmg" <<'PY' || fail "cmg outputs"
import json, os, sys
d = sys.argv[1]
r = json.load(open(d + "/results.json"))
want = {"sp", "mep", "trajedi", "comedi", "gamma", "goat", "goat_faithful", "minimax"}
assert set(r["methods"]) == want, r["methods"].keys()
for m, v in r["methods"].items():
    assert 0 <= v["expected_reward"] <= 1.2 and v["se"] >= 0 and v["seeds"] == 2, (m, v)
    assert abs(sum(v["coverage_seed0"]) - 1) < 1e-6 and len(v["coverage_seed0"]) == 8, (m, v)
h = json.load(open(d + "/heatmaps.json"))
assert h["n"] == 64 and set(h["heatmaps"]) == want
for m, x in h["heatmaps"].items():
    assert len(x) == 64 * 64 and abs(sum(x) - 1) < 1e-6 and min(x) >= 0, m
for f in ["heatmaps.png", "expected_reward.png"]:
    assert os.path.getsize(os.path.join(d, f)) > 1000, f
assert len(r["adversary_regret_seed0"]["goat"]) == 199, len(r["adversary_regret_seed0"]["goat"])  # no step-0 update
PY
"$goat" reproduce cmg --game no_such_game --out "$work/bad" > /dev/null 2>&1
[[ $? == 2 ]] || fail "an unknown game was not refused"
echo "cmg CLI: all checks passed"
