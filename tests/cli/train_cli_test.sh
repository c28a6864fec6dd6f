#!/usr/bin/env bash
# goat train sp through the binary: a tiny preset, a run stopped after 3 iterations and resumed
# ends with the same weights as an uninterrupted run; bad presets exit 2 naming the key. Then the
# human-data path: import-human-data, train bc, train bcrl against the BC checkpoint, the eval
# matrix with its heat map, and goat plot.
# Usage: train_cli_test.sh GOAT [DATA_DIR]  (DATA_DIR: tests/data)
set -uo pipefail
goat="$1"
data="${2:-$(dirname "$0")/../data}"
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
[[ "$(grep -vc eval_sparse_return "$work/straight/metrics.jsonl")" == 5 ]] || fail "metrics lines"
# The evaluation of the last iteration (the tiny preset's eval_interval is 25) has its own line.
[[ "$(grep -c '"eval_sparse_return"' "$work/straight/metrics.jsonl")" == 1 ]] || fail "eval line"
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
[[ "$(wc -l < "$work/split/metrics.jsonl")" == 6 ]] || fail "resumed metrics lines: $(wc -l < "$work/split/metrics.jsonl")"
[[ "$(grep eval_sparse_return "$work/straight/metrics.jsonl")" == "$(grep eval_sparse_return "$work/split/metrics.jsonl")" ]] \
  || fail "resumed run evaluates differently"
# The checkpoint plays through the registry.
out="$("$goat" eval --layout cramped_room --agents "$work/split/checkpoints/it_000005" greedy --episodes 1 --horizon 20 --json)" \
  || fail "eval of the checkpoint"
echo '{"envz": 2}' > "$work/bad.json"
err="$("$goat" train sp --preset "$work/bad.json" --out "$work/bad" 2>&1)"; rc=$?
[[ $rc == 2 && "$err" == *"'envz'"* ]] || fail "bad preset: rc=$rc $err"
err="$("$goat" train sp --preset nosuch --out "$work/bad2" 2>&1)"; rc=$?
[[ $rc == 2 && "$err" == *"fast"* ]] || fail "unknown preset: rc=$rc $err"
# The minibatch count is a preset key; the fast preset uses 4.
echo '{"envs": 2, "episode_length": 20, "chunk_length": 10, "ppo_epochs": 1, "conv_channels": [4, 8, 4], "hidden": 16, "env_steps": 40, "minibatches": 2, "threads": 1}' > "$work/mb.json"
"$goat" train sp --layout cramped_room --preset "$work/mb.json" --out "$work/mb" > /dev/null 2>&1 || fail "minibatch preset"

# Human data: import (replay check, reward ratio), BC, BC+RL, eval matrix, plots.
cc="$data/human/counter_circuit_o_1order__2019__all_dummy_subset.jsonl.gz"
"$goat" import-human-data "$cc" "$data/human/cramped_room__2020__train_debug.jsonl.gz" --out "$work/human.jsonl" \
  > "$work/import.out" 2> "$work/import.err" || fail "import: $(cat "$work/import.err")"
python3 - "$work/import.out" <<'PY' || fail "import summary: $(cat "$work/import.out")"
import json, sys
s = json.load(open(sys.argv[1]))
assert s["trials"] == 2 and s["steps"] == 1204 + 301 and s["mismatched_steps"] == 0, s
r = {t["layout"]: t for t in s["trials_report"]}
assert r["counter_circuit_o_1order"]["old_dynamics"] and r["counter_circuit_o_1order"]["recorded_over_engine_reward_ratio"] == [0.25]
assert r["counter_circuit_o_1order"]["engine_sparse_total"] == 280
assert not r["cramped_room"]["old_dynamics"] and r["cramped_room"]["recorded_over_engine_reward_ratio"] == [1.0]
PY
[[ "$(wc -l < "$work/human.jsonl")" == 2 ]] || fail "dataset lines"
"$goat" import-human-data "$work/tiny.json" --out "$work/x.jsonl" > /dev/null 2>&1
[[ $? == 2 ]] || fail "a .json preset was accepted as human data"
err="$("$goat" train bc --data "$work/human.jsonl" --out "$work/bc_mixed" 2>&1)"; rc=$?
[[ $rc == 2 && "$err" == *"--layout"* ]] || fail "mixed layouts: rc=$rc $err"
"$goat" train bc --data "$work/human.jsonl" --layout counter_circuit_o_1order --epochs 15 --out "$work/bc" \
  > "$work/bc.out" 2> "$work/bc.err" || fail "train bc: $(cat "$work/bc.err")"
python3 - "$work/bc.out" <<'PY' || fail "bc result: $(cat "$work/bc.out")"
import json, sys
r = json.load(open(sys.argv[1]))
assert r["best"]["val_accuracy"] > r["majority_val_accuracy"], r
assert r["train_samples"] + r["val_samples"] == 2 * 1203, r
PY
[[ -f "$work/bc/checkpoints/best/model.safetensors" && "$(wc -l < "$work/bc/metrics.jsonl")" == 15 ]] || fail "bc run files"
"$goat" train bcrl --layout counter_circuit_o_1order --partner "$work/bc/checkpoints/best" \
  --preset "$work/tiny.json" --iterations 2 --out "$work/bcrl" > /dev/null 2> "$work/bcrl.err" || fail "bcrl: $(cat "$work/bcrl.err")"
grep -q '"train bcrl"' "$work/bcrl/run.json" || fail "bcrl run.json"
grep -q '"algorithm": *"bcrl"' "$work/bcrl/checkpoints/it_000002/config.json" || fail "bcrl checkpoint algorithm"
err="$("$goat" train bcrl --layout cramped_room --partner "$work/bc/checkpoints/best" --preset "$work/tiny.json" --out "$work/bcrl2" 2>&1)"; rc=$?
[[ $rc == 2 && "$err" == *"counter_circuit_o_1order"* ]] || fail "partner for another layout: rc=$rc $err"
# Eval matrix: 2 agents x 2 partners, old dynamics taken from the checkpoints.
"$goat" eval --layout counter_circuit_o_1order --agents "$work/bc/checkpoints/best" "$work/bcrl/checkpoints/it_000002" \
  --partners "$work/bc/checkpoints/best" greedy --episodes 2 --horizon 50 --out "$work/matrix.json" \
  --heatmap "$work/matrix.png" > "$work/matrix.out" || fail "eval matrix"
python3 - "$work/matrix.json" <<'PY' || fail "matrix json: $(cat "$work/matrix.json")"
import json, sys
m = json.load(open(sys.argv[1]))
assert m["old_dynamics"] is True and len(m["matrix"]) == 2 and len(m["matrix"][0]) == 2, m
for row in m["matrix"]:
    for cell in row:
        orders = 1 if cell["agent"] == cell["partner"] else 2  # one seat order for self-play
        assert cell["sparse_return"]["n"] == 2 * orders and len(cell["orders"]) == orders, cell
PY
[[ "$(head -c 8 "$work/matrix.png" | od -An -tx1 | tr -d ' ')" == 89504e470d0a1a0a ]] || fail "heat map is not a PNG"
"$goat" plot "$work/straight" > /dev/null || fail "plot sp"
"$goat" plot "$work/bc" --out "$work/bc.png" > /dev/null || fail "plot bc"
[[ -s "$work/straight/curves.png" && -s "$work/bc.png" ]] || fail "plot files"
# The smoke presets: a population member and a cooperator train, evaluate (in memory, both seats)
# and resume; the checkpoint records the env steps it was trained for.
"$goat" train sp --layout cramped_room --preset smoke_sp --seed 2 --iterations 3 --out "$work/smoke_straight" \
  > /dev/null 2> "$work/smoke.err" || fail "smoke_sp: $(cat "$work/smoke.err")"
"$goat" train sp --layout cramped_room --preset smoke_sp --seed 2 --iterations 2 --out "$work/smoke_split" \
  > /dev/null 2>&1 || fail "smoke_sp first part"
"$goat" train sp --out "$work/smoke_split" --resume --iterations 1 > /dev/null 2>&1 || fail "smoke_sp resume"
cmp -s "$work/smoke_straight/checkpoints/it_000003/model.safetensors" "$work/smoke_split/checkpoints/it_000003/model.safetensors" \
  || fail "smoke_sp resumed run ends with other weights"
# A run stopped before its first checkpoint resumes from the start without duplicate metrics.
cp -r "$work/smoke_split" "$work/smoke_nockpt" && rm -rf "$work/smoke_nockpt/checkpoints/"*
"$goat" train sp --out "$work/smoke_nockpt" --resume --iterations 3 > /dev/null 2>&1 || fail "resume without checkpoints"
cmp -s "$work/smoke_straight/checkpoints/it_000003/model.safetensors" "$work/smoke_nockpt/checkpoints/it_000003/model.safetensors" \
  || fail "resume without checkpoints ends with other weights"
[[ "$(grep -c '"iteration":1,' "$work/smoke_nockpt/metrics.jsonl")" == 1 ]] || fail "duplicate metrics after a resume from scratch"
python3 - "$work/smoke_straight" <<'PY' || fail "smoke_sp run files"
import json, sys
d = sys.argv[1]
lines = [json.loads(l) for l in open(d + "/metrics.jsonl")]
ev = [l for l in lines if "eval" in l]
assert len(ev) == 1 and ev[0]["iteration"] == 2 and set(ev[0]["eval"]) == {"self"}, ev
assert ev[0]["eval"]["self"]["episodes"] == 4, ev
c = json.load(open(d + "/checkpoints/it_000003/config.json"))
assert c["steps"] == 3 * 4 * 400 and c["architecture"]["type"] == "feedforward", c
assert json.load(open(d + "/run.json"))["preset"] == "smoke_sp"
PY
"$goat" train bcrl --layout counter_circuit_o_1order --partner "$work/bc/checkpoints/best" --preset smoke \
  --iterations 2 --out "$work/smoke_bcrl" > /dev/null 2> "$work/smoke_bcrl.err" || fail "smoke bcrl: $(cat "$work/smoke_bcrl.err")"
python3 - "$work/smoke_bcrl" <<'PY' || fail "smoke bcrl run files"
import json, sys
d = sys.argv[1]
ev = [json.loads(l) for l in open(d + "/metrics.jsonl") if '"eval"' in l]
assert len(ev) == 1 and set(ev[0]["eval"]) == {"partner"}, ev
c = json.load(open(d + "/checkpoints/it_000002/config.json"))
assert c["architecture"]["type"] == "recurrent" and c["steps"] == 2 * 4 * 400 and c["algorithm"] == "bcrl", c
PY
"$goat" plot "$work/nosuch" > /dev/null 2>&1
[[ $? == 2 ]] || fail "plot of a missing run"
echo "train CLI: all checks passed"
