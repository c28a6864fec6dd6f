#!/usr/bin/env bash
# goat reproduce overcooked --preset smoke: the whole pipeline (populations, quality gate, VAE,
# FCP / MEP / CoMeDi / GAMMA / GOAT / MiniMax cooperators, evaluation, report), killed with SIGKILL after
# its first stage and run again: it continues from where it stopped and finishes with every stage
# marked done, results.json holding every method and report.md with its figures.
# Usage: reproduce_cli_test.sh GOAT
set -uo pipefail
goat="$1"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }
out="$work/pipe"
"$goat" reproduce overcooked --layout cramped_room --preset smoke --out "$out" > /dev/null 2> "$work/first.err" &
pid=$!
for _ in $(seq 1 1200); do
  [[ -f "$out/stages/pop_sp.json" ]] && break
  sleep 0.1
done
kill -9 "$pid" 2> /dev/null
wait "$pid" 2> /dev/null
[[ -f "$out/stages/pop_sp.json" ]] || fail "the first stage never finished: $(tail -3 "$work/first.err")"
[[ ! -f "$out/results.json" ]] || fail "the pipeline finished before it was killed"
"$goat" reproduce overcooked --layout cramped_room --preset smoke --out "$out" > "$work/second.out" 2> "$work/second.err" \
  || fail "resumed pipeline: $(tail -5 "$work/second.err")"
grep -q "== stage pop_sp" "$work/second.err" && fail "the finished stage ran again"
python3 - "$out" "$work/second.out" <<'PY' || fail "pipeline outputs"
import json, os, sys
d = sys.argv[1]
r = json.load(open(d + "/results.json"))
assert json.load(open(sys.argv[2])) == r
assert set(r["methods"]) == {"fcp", "mep", "comedi", "gamma", "goat", "minimax"}, r["methods"].keys()
for m, v in r["methods"].items():
    assert len(v["seeds"]) == 1 and set(v["seeds"][0]["partners"]) == {"sp2_mid", "sp2_final", "greedy"}, (m, v)
    assert v["held_out"]["mean"] >= 0 and v["greedy"]["mean"] >= 0, v
stages = ["pop_sp", "pop_mep", "pop_comedi", "gate", "vae", "evaluate"] + ["coop_%s_seed1" % m for m in r["methods"]]
for s in stages:
    j = json.load(open("%s/stages/%s.json" % (d, s)))
    assert j["done"] and j["wall_s"] >= 0, (s, j)
    assert s in r["stages_wall_s"], s
pop = json.load(open(d + "/pops/sp/population.json"))
assert [m["role"] for m in pop["members"]].count("held_out") == 3, pop
com = json.load(open(d + "/pops/comedi/population.json"))
assert [m["name"] for m in com["members"]] == ["comedi1_final", "comedi2_final"], com
md = open(d + "/report.md").read()
assert "| goat | 1 |" in md and "curves.png" in md and "matrix.png" in md, md
assert "VAE (kappa 100): epoch" in md and "marginal-action baseline" in md, md
for f in ["curves.png", "matrix.png"]:
    assert os.path.getsize(os.path.join(d, f)) > 1000, f
PY
# --bundle on the finished pipeline copies the final cooperators (no stage runs again) and writes
# the index; the agent names it gives are accepted by goat eval.
"$goat" reproduce overcooked --layout cramped_room --preset smoke --out "$out" --bundle "$work/ck" > /dev/null \
  2> "$work/bundle.err" || fail "bundle: $(tail -3 "$work/bundle.err")"
grep -q "== stage" "$work/bundle.err" && fail "bundling ran a stage again"
python3 - "$work/ck" <<'PY' || fail "bundle contents"
import json, os, sys
root = sys.argv[1]
idx = json.load(open(root + "/index.json"))["checkpoints"]
assert sorted(e["method"] for e in idx) == ["comedi", "fcp", "gamma", "goat", "mep"], idx
for e in idx:
    assert e["layout"] == "cramped_room" and e["seed"] == 1, e
    assert e["agent"] == "%s:cramped_room:seed1" % e["method"], e
    d = "%s/cramped_room/%s/seed1" % (root, e["method"])
    for f in ["model.safetensors", "config.json", "training.json", "metrics.jsonl", "evaluation.json"]:
        assert os.path.getsize(os.path.join(d, f)) > 0, (d, f)
    t = json.load(open(d + "/training.json"))
    assert t["pipeline_command"].startswith("goat reproduce overcooked --layout cramped_room --preset smoke"), t
    assert t["run"]["config"]["env_steps"] > 0 and t["stage"] == "coop_%s_seed1" % e["method"], t
    ev = json.load(open(d + "/evaluation.json"))
    assert set(ev["partners"]) == {"sp2_mid", "sp2_final", "greedy"}, ev
PY
GOAT_CHECKPOINTS="$work/ck" "$goat" eval --layout cramped_room --agents goat:cramped_room:seed1 --partners greedy \
  --episodes 1 > "$work/eval.out" 2> "$work/eval.err" || fail "a bundled agent does not play: $(tail -3 "$work/eval.err")"
# …with the dynamics it was trained with (the registry name leads to the checkpoint's config).
grep -q "(old dynamics)" "$work/eval.out" "$work/eval.err" || fail "a bundled agent was evaluated with new dynamics"
# A gate the populations cannot pass: they train on once to the raised budget, the gate is
# measured again and recorded as failed, and the pipeline goes on (here with one method).
"$goat" reproduce overcooked --layout cramped_room --preset smoke --gate 1000 --gate-steps 56000 --methods fcp \
  --out "$work/gate" > /dev/null 2> "$work/gate.err" || fail "gated pipeline: $(tail -3 "$work/gate.err")"
grep -q "quality gate failed: training the populations on to 56000" "$work/gate.err" || fail "no extension: $(grep gate "$work/gate.err")"
python3 - "$work/gate" <<'PY' || fail "gated pipeline outputs"
import json, sys
d = sys.argv[1]
g = json.load(open(d + "/stages/gate.json"))
assert g["passed"] is False and g["attempt"] == 1 and g["extended_to"] == 56000, g
for run in ["pops/sp/runs/sp1", "pops/sp/runs/sp2"]:
    assert json.load(open("%s/%s/run.json" % (d, run)))["config"]["env_steps"] == 56000
finals = [m for m in json.load(open(d + "/pops/sp/population.json"))["members"] if m["stage"] == "final"]
assert all(m["env_steps"] > 50400 for m in finals), finals
assert set(json.load(open(d + "/results.json"))["methods"]) == {"fcp"}
assert "FAILED" in open(d + "/report.md").read()
PY
# BC+RL alone: BC proxies from human games (bc_train on the first half, bc_test on the second),
# the BC+RL cooperator, bc_test as an evaluation partner; no MEP population and no VAE.
data="$(dirname "$0")/../data/human/cramped_room__2019__all_dummy_subset.jsonl.gz"
"$goat" reproduce overcooked --layout cramped_room --preset smoke --methods bcrl --human-data "$data" \
  --out "$work/bcrl" > /dev/null 2> "$work/bcrl.err" || fail "bcrl pipeline: $(tail -3 "$work/bcrl.err")"
python3 - "$work/bcrl" <<'PY' || fail "bcrl pipeline outputs"
import json, os, sys
d = sys.argv[1]
r = json.load(open(d + "/results.json"))
assert set(r["methods"]) == {"bcrl"}, r["methods"].keys()
m = r["methods"]["bcrl"]
assert set(m["seeds"][0]["partners"]) == {"sp2_mid", "sp2_final", "greedy", "bc_test"}, m
assert "bc_test" in m and m["bc_test"]["mean"] >= 0, m
run = json.load(open(d + "/coop/bcrl/seed1/run.json"))
assert run["partner"].endswith("bc/train/checkpoints/best") and run["eval_checkpoints"][0]["name"] == "bc_test", run
bc = json.load(open(d + "/stages/bc.json"))
assert bc["train"]["train_samples"] > 0 and bc["test"]["train_samples"] > 0, bc
assert not os.path.exists(d + "/stages/pop_mep.json") and not os.path.exists(d + "/stages/vae.json")
assert "bc_test |" in open(d + "/report.md").read()
PY
"$goat" reproduce overcooked --layout cramped_room --preset smoke --methods bcrl --out "$work/nobc" > /dev/null 2>&1
[[ $? == 2 ]] || fail "bcrl without --human-data was not refused"
# Another layout into the same directory is refused.
"$goat" reproduce overcooked --layout counter_circuit_o_1order --preset smoke --out "$out" > /dev/null 2>&1
[[ $? == 2 ]] || fail "a pipeline for another layout was not refused"
"$goat" reproduce overcooked --layout no_such_layout --preset smoke --out "$work/bad" > /dev/null 2>&1
[[ $? == 2 ]] || fail "a bad layout was not refused"
[[ ! -e "$work/bad/pipeline.json" ]] || fail "a refused pipeline left files behind"
echo "reproduce CLI: all checks passed"
