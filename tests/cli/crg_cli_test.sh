#!/usr/bin/env bash
# goat reproduce crg --preset smoke: every method runs, results.json has the keys the issue names
# (lower-case methods, average_score and se, 11 per-heuristic means), the figures are written, a
# second run reuses every finished stage, and bad input is refused.
# Usage: crg_cli_test.sh GOAT
set -uo pipefail
goat="$1"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }
"$goat" reproduce crg --preset smoke --out "$work/crg" > "$work/out.json" 2> "$work/err" || fail "reproduce crg: $(tail -3 "$work/err")"
python3 - "$work/crg" "$work/out.json" <<'PY' || fail "crg outputs"
import json, os, sys
d = sys.argv[1]
r = json.load(open(d + "/results.json"))
want = {"sp", "fcp", "mep", "gamma", "goat", "minimax"}
assert set(r["methods"]) == want, r["methods"].keys()
assert r["heuristic_numbering"] == "BRDiv"
for m, v in r["methods"].items():
    assert 0 <= v["average_score"] <= 1 and v["se"] >= 0 and len(v["seeds"]) == 2, (m, v)
    assert len(v["per_heuristic"]) == 11 and len(v["per_heuristic_se"]) == 11, (m, v)
    assert abs(sum(v["per_heuristic"]) / 11 - v["average_score"]) < 1e-9, m
out = json.load(open(sys.argv[2]))
assert {m: v["average_score"] for m, v in out["methods"].items()} == {m: v["average_score"] for m, v in r["methods"].items()}
assert "marginal_baseline" in r["vae"] and "selection" in r["vae"], r["vae"].keys()
for f in ["average_score.png", "per_heuristic.png", "curves.png"]:
    assert os.path.getsize(os.path.join(d, f)) > 1000, f
PY
"$goat" reproduce crg --preset smoke --out "$work/crg" > "$work/out2.json" 2> "$work/err2" || fail "second run"
grep -q "steps" "$work/err2" && fail "a finished stage trained again: $(head -3 "$work/err2")"
cmp -s "$work/out.json" "$work/out2.json" || fail "the second run's results differ"
"$goat" reproduce crg --preset full --out "$work/crg" > /dev/null 2>&1
[[ $? == 2 ]] || fail "other settings into the same directory were not refused"
"$goat" reproduce crg --preset smoke --methods sp,lipo --out "$work/bad" > /dev/null 2>&1
[[ $? == 2 ]] || fail "an unknown method was not refused"
"$goat" reproduce crg --preset huge --out "$work/bad" > /dev/null 2>&1
[[ $? == 2 ]] || fail "an unknown preset was not refused"
echo "crg CLI: all checks passed"
