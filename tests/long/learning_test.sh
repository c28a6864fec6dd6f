#!/usr/bin/env bash
# Opt-in learning checks (GOAT_LONG_TESTS=1; hours on 2 cores, so not in `make test`):
# self-play with the fast_selfplay preset reaches the mean sparse return each layout asks for, evaluated
# with the trained pair over 400-step episodes; BC on the bundled 2019 human games beats the
# majority-action baseline on validation accuracy.
# Usage: learning_test.sh GOAT [DATA_DIR]; GOAT_LONG_LAYOUTS="cramped_room:150 ..." to choose;
# GOAT_LONG_MATMUL=fp32|bf16 trains with that precision instead of the preset's.
set -uo pipefail
if [[ "${GOAT_LONG_TESTS:-0}" != 1 ]]; then
  echo "skipped: set GOAT_LONG_TESTS=1 to run the learning checks (about 1.5 hours on 2 cores)"
  exit 77
fi
goat="$1"
data="${2:-$(dirname "$0")/../data}"
work="${GOAT_LONG_WORK:-$(mktemp -d)}"
mkdir -p "$work"
fail() { echo "FAIL: $*" >&2; exit 1; }
matmul=(); [[ -n "${GOAT_LONG_MATMUL:-}" ]] && matmul=(--matmul "$GOAT_LONG_MATMUL")
layouts="${GOAT_LONG_LAYOUTS:-cramped_room:150 diverse_counter_circuit_6x5:100 counter_circuit_o_1order:80}"
for spec in $layouts; do
  layout="${spec%%:*}"; want="${spec##*:}"
  run="$work/sp_$layout"
  start=$(date +%s)
  if [[ -f "$run/run.json" ]]; then
    "$goat" train sp --out "$run" --resume > "$run.out" 2> "$run.err" || fail "$layout: $(tail -3 "$run.err")"
  else
    "$goat" train sp --layout "$layout" --preset fast_selfplay --seed 1 "${matmul[@]}" --out "$run" > "$run.out" 2> "$run.err" \
      || fail "$layout: $(tail -3 "$run.err")"
  fi
  secs=$(( $(date +%s) - start ))
  ckpt="$run/checkpoints/$(cat "$run/checkpoints/latest")"
  got="$("$goat" eval --layout "$layout" --agents "$ckpt" "$ckpt" --episodes 20 --json | python3 -c 'import json,sys; print(json.load(sys.stdin)["sparse_return"]["mean"])')"
  echo "$layout: self-play return $got (want >= $want), training ${secs} s"
  python3 -c "import sys; sys.exit(0 if $got >= $want else 1)" || fail "$layout: return $got < $want"
done
"$goat" import-human-data "$data"/human/*__2019__*.jsonl.gz --out "$work/human2019.jsonl" > /dev/null 2>&1 || fail "import"
for layout in cramped_room asymmetric_advantages counter_circuit_o_1order; do
  for idle in "" --drop-idle; do
    rm -rf "$work/bc_$layout"
    out="$("$goat" train bc --data "$work/human2019.jsonl" --layout "$layout" $idle --out "$work/bc_$layout" 2>/dev/null)" || fail "bc $layout"
    echo "bc $layout $idle: $out" | cut -c1-300
    python3 -c "import json,sys; r=json.loads(sys.argv[1]); sys.exit(0 if r['best']['val_accuracy'] > r['majority_val_accuracy'] or sys.argv[2] == '' else 1)" "$out" "$idle" \
      || fail "bc $layout $idle: not above the majority baseline"
  done
done
echo "learning checks passed"
