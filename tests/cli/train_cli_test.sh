#!/usr/bin/env bash
# goat train sp through the binary: a tiny preset, a run stopped after 3 iterations and resumed
# ends with the same weights as an uninterrupted run; bad presets exit 2 naming the key.
set -uo pipefail
goat="$1"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }

cat > "$work/tiny.json" <<'JSON'
{"envs": 2, "episode_length": 20, "chunk_length": 10, "ppo_epochs": 1, "conv_channels": [4, 8, 4],
 "hidden": 16, "recurrent": true, "env_steps": 200, "checkpoint_interval": 2, "log_interval": 1,
 "shaping_horizon": 1000, "threads": 1}
JSON
"$goat" train sp --layout cramped_room --preset "$work/tiny.json" --seed 4 --out "$work/straight" \
  > "$work/straight.out" 2> "$work/straight.err" || fail "straight run: $(cat "$work/straight.err")"
[[ "$(cat "$work/straight.out")" == *'"iterations":5'* ]] || fail "straight: $(cat "$work/straight.out")"
[[ "$(wc -l < "$work/straight/metrics.jsonl")" == 5 ]] || fail "metrics lines"
"$goat" train sp --layout cramped_room --preset "$work/tiny.json" --seed 4 --out "$work/split" \
  --iterations 3 > /dev/null 2>&1 || fail "first part"
[[ "$(cat "$work/split/checkpoints/latest")" == it_000003 ]] || fail "latest after 3: $(cat "$work/split/checkpoints/latest")"
# A second start without --resume is refused; --resume continues from it_000003.
"$goat" train sp --layout cramped_room --preset "$work/tiny.json" --out "$work/split" > /dev/null 2>&1
[[ $? == 2 ]] || fail "a second run into the same directory was not refused"
"$goat" train sp --out "$work/split" --resume > "$work/split.out" 2> "$work/split.err" || fail "resume: $(cat "$work/split.err")"
[[ "$(cat "$work/split.err")" == *"resuming"*"iteration 3"* ]] || fail "resume message: $(cat "$work/split.err")"
cmp -s "$work/straight/checkpoints/it_000005/model.safetensors" "$work/split/checkpoints/it_000005/model.safetensors" \
  || fail "resumed run ends with other weights"
cmp -s "$work/straight/checkpoints/it_000005/trainer.safetensors" "$work/split/checkpoints/it_000005/trainer.safetensors" \
  || fail "resumed run ends with another critic/optimiser state"
[[ "$(wc -l < "$work/split/metrics.jsonl")" == 5 ]] || fail "resumed metrics lines: $(wc -l < "$work/split/metrics.jsonl")"
# The checkpoint plays through the registry.
out="$("$goat" eval --layout cramped_room --agents "$work/split/checkpoints/it_000005" greedy --episodes 1 --horizon 20 --json)" \
  || fail "eval of the checkpoint"
echo '{"envz": 2}' > "$work/bad.json"
err="$("$goat" train sp --preset "$work/bad.json" --out "$work/bad" 2>&1)"; rc=$?
[[ $rc == 2 && "$err" == *"'envz'"* ]] || fail "bad preset: rc=$rc $err"
err="$("$goat" train sp --preset nosuch --out "$work/bad2" 2>&1)"; rc=$?
[[ $rc == 2 && "$err" == *"fast"* ]] || fail "unknown preset: rc=$rc $err"
echo "train CLI: all checks passed"
