#!/usr/bin/env bash
# Training on DDS workers through the binaries, on loopback and a DDS domain of this test's own:
# `goat train sp --workers dds:2` with two `goat worker --rollouts` processes; one worker is killed
# with SIGKILL while it runs an order of iteration 2 and a new one started. The run ends with
# weights and metrics identical to the same sharded run in one process, and says it re-issued work.
set -uo pipefail
goat="$1"
work="$(mktemp -d)"
pids=()
trap 'for p in "${pids[@]}"; do kill -9 $p 2>/dev/null; done; rm -rf "$work"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }
domain=$(( (($$ + 97) % 200) + 1 ))
cat > "$work/preset.json" <<JSON
{"envs": 8, "episode_length": 200, "chunk_length": 10, "env_steps": 100000000, "ppo_epochs": 1, "minibatches": 2,
 "conv_channels": [32, 64, 32], "hidden": 64, "log_interval": 1, "checkpoint_interval": 100, "eval_interval": 1000,
 "eval_episodes": 2, "threads": 1, "shaping_horizon": 1000000}
JSON
iters=4
"$goat" train sp --preset "$work/preset.json" --seed 5 --rollout-shards 4 --iterations $iters --out "$work/local" \
  > "$work/local.json" 2> "$work/local.log" || fail "local run: $(cat "$work/local.log")"

"$goat" worker --domain $domain --rollouts --verbose --name first 2> "$work/first.log" &
first=$!; pids+=($first)
"$goat" worker --domain $domain --rollouts --verbose --name second 2> "$work/second.log" &
pids+=($!)
"$goat" train sp --preset "$work/preset.json" --seed 5 --workers dds:2 --dds-domain $domain --rollout-shards 4 \
  --iterations $iters --out "$work/remote" > "$work/remote.json" 2> "$work/remote.log" &
trainer=$!; pids+=($trainer)
# Kill `first` as soon as it starts an order of policy version 2 (the weights after two updates).
killed=""
for _ in $(seq 6000); do
  if grep -q "(policy version 2) attempt [0-9]*: start" "$work/first.log"; then
    kill -9 $first; killed=yes; break
  fi
  kill -0 $trainer 2>/dev/null || break
  sleep 0.02
done
[ -n "$killed" ] || fail "worker first never started an order of policy version 2: $(cat "$work/first.log") $(cat "$work/remote.log")"
"$goat" worker --domain $domain --rollouts --verbose --name third 2> "$work/third.log" &
pids+=($!)
wait $trainer || fail "the distributed run failed: $(cat "$work/remote.log")"
cat "$work/remote.json"
grep -q '"reissued": *[1-9]' "$work/remote.json" || fail "nothing was re-issued: $(cat "$work/remote.json")"
grep -q "is gone: shard" "$work/remote.log" || fail "the trainer did not say it re-issued: $(cat "$work/remote.log")"
ckpt() { echo "$1/checkpoints/$(cat "$1/checkpoints/latest")"; }
cmp "$(ckpt "$work/local")/model.safetensors" "$(ckpt "$work/remote")/model.safetensors" \
  || fail "the distributed run's weights differ from the local sharded run's"
cmp "$(ckpt "$work/local")/trainer.safetensors" "$(ckpt "$work/remote")/trainer.safetensors" \
  || fail "the distributed run's critic and optimiser state differ"
# Metrics agree except for timings.
strip() { python3 -c '
import json, sys
for line in open(sys.argv[1]):
    j = json.loads(line)
    for k in list(j):
        if k.endswith("_s") or k in ("time", "wall_s", "steps_per_s"): del j[k]
    print(json.dumps(j, sort_keys=True))' "$1"; }
diff <(strip "$work/local/metrics.jsonl") <(strip "$work/remote/metrics.jsonl") > "$work/diff.txt" \
  || fail "metrics differ: $(head -5 "$work/diff.txt")"
echo "PASS: distributed training equals the local sharded run; work re-issued after a SIGKILL"
