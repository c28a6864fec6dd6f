#!/usr/bin/env bash
# goat reproduce overcooked --preset smoke: the pipeline in stages that survive the end of any job.
#  1. A reference run, uninterrupted.
#  2. The same pipeline in a git repository: stopped after its second stage (--max-stages 2, exit
#     3), every file checked against the stages' kept manifests, committed; continued in a fresh
#     clone with --stop-after (stopped inside a stage at an iteration boundary, exit 3), committed;
#     finished in a second fresh clone. Its weights' digests and results.json (timings aside) equal
#     the reference's, and no finished stage ran again.
#  3. Bundling, the per-unit gate, BC+RL, and refusals.
# Usage: reproduce_cli_test.sh GOAT
set -uo pipefail
goat="$1"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }
command -v git > /dev/null || fail "git is needed"
methods=fcp,comedi,gamma,goat
run() {  # run DIR [ARGS…]: the smoke pipeline into DIR/pipe
  local d="$1"
  shift
  (cd "$d" && "$goat" reproduce overcooked --layout cramped_room --preset smoke --methods "$methods" --out pipe "$@")
}
mkdir -p "$work/ref"
run "$work/ref" > "$work/ref.out" 2> "$work/ref.err" || fail "reference run: $(tail -5 "$work/ref.err")"

# --- 2. Stopped, cloned, continued, cloned, finished -----------------------------------------------
g() { git -C "$1" -c user.name=test -c user.email=test@example.invalid "${@:2}"; }
mkdir -p "$work/repo"
g "$work/repo" init -q
run "$work/repo" --max-stages 2 > "$work/a.out" 2> "$work/a.err"
[[ $? == 3 ]] || fail "--max-stages 2 did not stop with status 3: $(tail -3 "$work/a.err")"
python3 - "$work/repo/pipe" "$work/a.out" <<'PY' || fail "after two stages"
import json, os, sys
d = sys.argv[1]
out = json.load(open(sys.argv[2]))
assert out["stopped"] and out["remaining"][0] == "pop_sp", out
kept = set()
for f in os.listdir(d + "/stages"):
    j = json.load(open(os.path.join(d, "stages", f)))
    assert j["done"] and j["jobs"] == 1, (f, j)
    kept |= set(j["kept"])
assert sorted(os.listdir(d + "/stages")) == ["pop_sp_sp1.json", "pop_sp_sp2.json"]
fixed = {"pipeline.json", "pops/sp/population_run.json"}
files = set()
for root, _, names in os.walk(d):
    for n in names:
        files.add(os.path.relpath(os.path.join(root, n), d))
extra = {f for f in files - kept - fixed if not f.startswith("stages/")}
assert not extra, sorted(extra)  # nothing but what the manifests keep
assert not any("checkpoints" in f for f in files), files
assert "pops/sp/members/sp1_final/model.safetensors" in kept and "pops/sp/runs/sp1/metrics.jsonl" in kept
PY
g "$work/repo" add -A && g "$work/repo" commit -qm "two stages" || fail "commit"
git clone -q "$work/repo" "$work/clone1" || fail "clone"
# Stops inside a stage (the MEP population trains for ~10 s): a checkpoint to resume from is saved.
run "$work/clone1" --stop-after 0.08 > "$work/b.out" 2> "$work/b.err"
[[ $? == 3 ]] || fail "--stop-after did not stop with status 3: $(tail -3 "$work/b.err")"
grep -q "== stage pop_sp_sp" "$work/b.err" && fail "a finished stage ran again in the clone"
grep -q "checkpoint saved; it resumes from there" "$work/b.err" || fail "no mid-stage stop: $(tail -5 "$work/b.err")"
g "$work/clone1" add -A && g "$work/clone1" commit -qm "stopped inside a stage" || fail "commit"
git clone -q "$work/clone1" "$work/clone2" || fail "clone"
run "$work/clone2" > "$work/c.out" 2> "$work/c.err" || fail "finishing in the second clone: $(tail -5 "$work/c.err")"
grep -q "resuming" "$work/c.err" || fail "the second clone did not resume the stopped stage"
python3 - "$work/ref/pipe" "$work/clone2/pipe" "$work/c.out" <<'PY' || fail "resumed pipeline differs from the reference"
import json, os, sys
ref, got = sys.argv[1], sys.argv[2]
def results(d):
    r = json.load(open(d + "/results.json"))
    r.pop("stages_wall_s")
    return r
assert json.load(open(sys.argv[3]))["methods"] == json.load(open(got + "/results.json"))["methods"]
assert results(ref) == results(got), "results.json differs"
def kept(d):
    k = {}
    for f in os.listdir(d + "/stages"):
        j = json.load(open(os.path.join(d, "stages", f)))
        assert j["done"], f
        k.update(j["kept"])
    return k
kr, kg = kept(ref), kept(got)
assert set(kr) == set(kg), set(kr) ^ set(kg)
weights = [f for f in kr if f.endswith(".safetensors")]
assert len(weights) > 20, weights
for f in weights:
    assert kr[f] == kg[f], f  # every actor, VAE model and latent file bit-identical
# The tree holds only kept files (+ fixed ones, the report and figures).
for root, _, names in os.walk(got):
    for n in names:
        f = os.path.relpath(os.path.join(root, n), got)
        if ".git" in f or f.startswith("stages/") or f.endswith(".png") or f in ("report.md", "results.json", "pipeline.json"):
            continue
        assert f in kg or f.endswith("population_run.json") or f.endswith("population.json"), f
r = json.load(open(got + "/results.json"))
assert set(r["methods"]) == {"fcp", "comedi", "gamma", "goat"}, r["methods"].keys()
for m, v in r["methods"].items():
    s = v["seeds"][0]
    assert set(s["partners"]) == {"sp2_mid", "sp2_final", "greedy"}, (m, s)
    assert set(s["probes"]) == {"stay", "random", "self"}, (m, s)
    assert v["held_out"]["mean"] >= 0 and v["greedy"]["mean"] >= 0, v
assert os.path.exists(got + "/coop/goat/seed1/latents.safetensors")
assert all("latents" not in json.loads(l) for l in open(got + "/coop/goat/seed1/metrics.jsonl")), "latents left in the log"
pop = json.load(open(got + "/pops/sp/population.json"))
assert [m["role"] for m in pop["members"]].count("held_out") == 3, pop
com = json.load(open(got + "/pops/comedi/population.json"))
assert [m["name"] for m in com["members"]] == ["comedi1_final", "comedi2_final"], com
md = open(got + "/report.md").read()
assert "(`goat`) | 1 |" in md and "curves.png" in md and "matrix.png" in md, md
assert "Probes" in md and "own soups with greedy" in md and "GOAT's paired difference" in md, md
assert "VAE (kappa 100): epoch" in md and "marginal-action baseline" in md, md
for f in ["curves.png", "matrix.png"]:
    assert os.path.getsize(os.path.join(got, f)) > 1000, f
PY

# --- 3. Bundling, the gate, BC+RL, refusals ---------------------------------------------------------
out="$work/ref/pipe"
# --bundle on the finished pipeline copies the final cooperators (no stage runs again) and writes
# the index; the agent names it gives are accepted by goat eval.
# Cooperators that do not do their share are refused unless --bundle-unchecked (smoke ones often
# cannot cook alone); what each fails is named.
run "$work/ref" --bundle "$work/ck" > /dev/null 2> "$work/bundle.err"
rc=$?
if [[ $rc != 0 ]]; then
  [[ $rc == 2 ]] && grep -q "do not do their share" "$work/bundle.err" || fail "bundle refusal: $(tail -3 "$work/bundle.err")"
  [[ ! -e "$work/ck/index.json" ]] || fail "a refused bundle wrote an index"
  run "$work/ref" --bundle "$work/ck" --bundle-unchecked > /dev/null 2> "$work/bundle.err" \
    || fail "bundle: $(tail -3 "$work/bundle.err")"
fi
grep -q "== stage" "$work/bundle.err" && fail "bundling ran a stage again"
python3 - "$work/ck" <<'PY' || fail "bundle contents"
import json, os, sys
root = sys.argv[1]
idx = json.load(open(root + "/index.json"))["checkpoints"]
assert sorted(e["method"] for e in idx) == ["comedi", "fcp", "gamma", "goat"], idx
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
    assert set(ev["test"]) == {"sp2_mid", "sp2_final", "greedy"} and "self" in ev["probes"], ev
    assert "agent_deliveries" in ev["test"]["greedy"] and "partner_pottings" in ev["probes"]["stay"], ev
    share = t["does_its_share"]
    assert share is True or "soup" in share, share
PY
GOAT_CHECKPOINTS="$work/ck" "$goat" eval --layout cramped_room --agents goat:cramped_room:seed1 --partners greedy \
  --episodes 1 > "$work/eval.out" 2> "$work/eval.err" || fail "a bundled agent does not play: $(tail -3 "$work/eval.err")"
# …with the dynamics it was trained with (the registry name leads to the checkpoint's config).
grep -q "(old dynamics)" "$work/eval.out" "$work/eval.err" || fail "a bundled agent was evaluated with new dynamics"
# A gate the populations cannot pass: each seed trains on once to the raised budget, the gate is
# measured again and recorded as failed, and the pipeline goes on (here with one method).
"$goat" reproduce overcooked --layout cramped_room --preset smoke --gate 1000 --gate-steps 56000 --methods fcp \
  --out "$work/gate" > /dev/null 2> "$work/gate.err" || fail "gated pipeline: $(tail -3 "$work/gate.err")"
grep -q "sp1: below the gate, training on to 56000" "$work/gate.err" || fail "no extension: $(grep gate "$work/gate.err")"
python3 - "$work/gate" <<'PY' || fail "gated pipeline outputs"
import json, sys
d = sys.argv[1]
r = json.load(open(d + "/results.json"))
assert r["gate"]["passed"] is False and r["gate"]["gate"] == 1000, r["gate"]
for s in ["pop_sp_sp1", "pop_sp_sp2"]:
    g = json.load(open("%s/stages/%s.json" % (d, s)))["gate"]
    assert g["env_steps"] == 56000 and g["self_play"] < 1000, g
for run in ["pops/sp/runs/sp1", "pops/sp/runs/sp2"]:
    assert json.load(open("%s/%s/run.json" % (d, run)))["config"]["env_steps"] == 56000
finals = [m for m in json.load(open(d + "/pops/sp/population.json"))["members"] if m["stage"] == "final"]
assert all(m["env_steps"] > 50400 for m in finals), finals
assert set(r["methods"]) == {"fcp"}
assert "FAILED" in open(d + "/report.md").read()
PY
# BC+RL alone: BC proxies from human games (bc_train on the first half, bc_test on the second),
# the BC+RL cooperator, bc_test as a test partner; no MEP population and no VAE.
data="$(cd "$(dirname "$0")/../data/human" && pwd)/cramped_room__2019__all_dummy_subset.jsonl.gz"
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
assert run["partner"].endswith("bc/train/checkpoints/best") and not run["partner"].startswith("/"), run
bc = json.load(open(d + "/stages/bc.json"))
assert bc["train"]["train_samples"] > 0 and bc["test"]["train_samples"] > 0, bc
assert not os.path.exists(d + "/stages/pop_mep.json") and not os.path.exists(d + "/stages/vae.json")
assert "bc_test |" in open(d + "/report.md").read()
PY
"$goat" reproduce overcooked --layout cramped_room --preset smoke --methods bcrl --out "$work/nobc" > /dev/null 2>&1
[[ $? == 2 ]] || fail "bcrl without --human-data was not refused"
"$goat" reproduce overcooked --layout cramped_room --preset smoke --methods nosuch --out "$work/nom" > /dev/null 2>&1
[[ $? == 2 ]] || fail "an unknown method was not refused"
# Another layout into the same directory is refused.
"$goat" reproduce overcooked --layout counter_circuit_o_1order --preset smoke --out "$out" > /dev/null 2>&1
[[ $? == 2 ]] || fail "a pipeline for another layout was not refused"
"$goat" reproduce overcooked --layout no_such_layout --preset smoke --out "$work/bad" > /dev/null 2>&1
[[ $? == 2 ]] || fail "a bad layout was not refused"
[[ ! -e "$work/bad/pipeline.json" ]] || fail "a refused pipeline left files behind"
echo "reproduce CLI: all checks passed"
