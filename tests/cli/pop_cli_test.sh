#!/usr/bin/env bash
# goat train pop through the binary: a self-play population (two seeds, the last held out) and a
# MEP population, each with init / mid / final members whose checkpoints play through goat eval;
# a MEP run killed with SIGKILL and resumed ends with the same members as an uninterrupted one;
# bad requests exit 2.
# Usage: pop_cli_test.sh GOAT
set -uo pipefail
goat="$1"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }

cat > "$work/tiny.json" <<'JSON'
{"envs": 2, "episode_length": 20, "chunk_length": 10, "ppo_epochs": 1, "conv_channels": [4, 8, 4],
 "hidden": 16, "recurrent": false, "random_start": true, "placement_bonus": 5, "env_steps": 200,
 "checkpoint_interval": 2, "eval_interval": 4, "eval_episodes": 2, "log_interval": 1,
 "shaping_horizon": 100000, "threads": 1}
JSON
"$goat" train pop --method sp --members 2 --layout cramped_room --preset "$work/tiny.json" --seed 3 \
  --out "$work/sp" > "$work/sp.out" 2> "$work/sp.err" || fail "sp population: $(tail -3 "$work/sp.err")"
python3 - "$work/sp" "$work/sp.out" <<'PY' || fail "sp population files"
import json, os, sys
d = sys.argv[1]
p = json.load(open(d + "/population.json"))
assert p["method"] == "sp" and p["layout"] == "cramped_room", p
names = [m["name"] for m in p["members"]]
assert names == ["sp3_init", "sp3_mid", "sp3_final", "sp4_init", "sp4_mid", "sp4_final"], names
assert [m["role"] for m in p["members"]] == ["pool"] * 3 + ["held_out"] * 3, p
for m in p["members"]:
    assert os.path.exists(os.path.join(d, m["agent"], "model.safetensors")), m
    assert not os.path.exists(os.path.join(d, m["agent"], "trainer.safetensors")), m
out = json.load(open(sys.argv[2]))
assert out["pool"] == 3 and out["held_out"] == 3, out
# init is the policy after its first update (checkpointed even off the interval), when its logged
# return is the closest to 0.
init = {m["name"]: m for m in p["members"] if m["stage"] == "init"}
for m in init.values():
    if m["logged_return"] == 0:
        assert m["env_steps"] == 40, m
PY
"$goat" eval --layout cramped_room --agents "$work/sp/members/sp3_final" "$work/sp/members/sp4_final" --episodes 2 \
  --horizon 20 --json > "$work/eval.json" 2> "$work/eval.err" || fail "eval of members: $(cat "$work/eval.err")"
# A finished population resumes to the same index.
cp "$work/sp/population.json" "$work/sp_index.json"
"$goat" train pop --out "$work/sp" --resume > /dev/null 2>&1 || fail "resume of a finished population"
cmp -s "$work/sp/population.json" "$work/sp_index.json" || fail "a finished population changed on resume"

# A cooperator against the pool, evaluated against the held-out mid/final members and greedy.
cat > "$work/coop.json" <<'JSON'
{"envs": 2, "episode_length": 20, "chunk_length": 10, "ppo_epochs": 1, "conv_channels": [4, 8, 4],
 "hidden": 16, "recurrent": true, "env_steps": 200, "checkpoint_interval": 2, "eval_interval": 2,
 "eval_episodes": 2, "log_interval": 1, "shaping_horizon": 1000, "threads": 1}
JSON
"$goat" train coop --pool "$work/sp" --preset "$work/coop.json" --eval-agent greedy --iterations 2 \
  --out "$work/fcp" > "$work/fcp.out" 2> "$work/fcp.err" || fail "coop: $(tail -3 "$work/fcp.err")"
"$goat" train coop --out "$work/fcp" --resume --iterations 1 > /dev/null 2> "$work/fcp.err" \
  || fail "coop resume: $(tail -3 "$work/fcp.err")"
python3 - "$work/fcp" "$work/fcp.out" <<'PY' || fail "coop run files"
import json, sys
d = sys.argv[1]
out = json.load(open(sys.argv[2]))
assert out["method"] == "fcp" and out["pool"] == 3, out
assert out["eval_partners"] == ["sp4_mid", "sp4_final", "greedy"], out
ev = [json.loads(l) for l in open(d + "/metrics.jsonl") if '"eval"' in l]
assert ev and set(ev[0]["eval"]) == {"sp4_mid", "sp4_final", "greedy"}, ev
c = json.load(open(d + "/checkpoints/it_000003/config.json"))
assert c["algorithm"] == "fcp" and c["architecture"]["type"] == "recurrent", c
PY

# MEP: straight, and killed after its first checkpoint then resumed.
sed 's/"env_steps": 200/"env_steps": 1200/' "$work/tiny.json" > "$work/tiny_mep.json"
"$goat" train pop --method mep --members 2 --layout cramped_room --preset "$work/tiny_mep.json" --seed 5 \
  --out "$work/mep" > /dev/null 2> "$work/mep.err" || fail "mep population: $(tail -3 "$work/mep.err")"
"$goat" train pop --method mep --members 2 --layout cramped_room --preset "$work/tiny_mep.json" --seed 5 \
  --out "$work/mep_killed" > /dev/null 2>&1 &
pid=$!
for _ in $(seq 1 600); do
  [[ -f "$work/mep_killed/runs/mep/checkpoints/latest" ]] && break
  sleep 0.05
done
kill -9 "$pid" 2> /dev/null
wait "$pid" 2> /dev/null
"$goat" train pop --out "$work/mep_killed" --resume > /dev/null 2> "$work/mep_resume.err" \
  || fail "mep resume: $(tail -3 "$work/mep_resume.err")"
grep -q "resuming" "$work/mep_resume.err" || fail "the MEP run was not interrupted (it finished before the kill)"
for m in mep1_init mep1_mid mep1_final mep2_init mep2_mid mep2_final; do
  cmp -s "$work/mep/members/$m/model.safetensors" "$work/mep_killed/members/$m/model.safetensors" \
    || fail "killed and resumed MEP differs in $m"
done
grep -q '"mep_bonus"' "$work/mep/runs/mep/metrics.jsonl" || fail "no mep_bonus in the metrics"
python3 - "$work/mep" <<'PY' || fail "mep population files"
import json, sys
d = sys.argv[1]
p = json.load(open(d + "/population.json"))
assert p["method"] == "mep" and len(p["members"]) == 6 and all(m["role"] == "pool" for m in p["members"]), p
for m in p["members"]:
    if m["stage"] == "init" and m["logged_return"] == 0:
        assert m["env_steps"] == 40, m  # each member's first update is checkpointed
lines = [json.loads(l) for l in open(d + "/runs/mep/metrics.jsonl") if '"member"' in l]
assert [l["member"] for l in lines[:4]] == [0, 1, 0, 1], lines[:4]
assert all(l["mep_bonus"] > 0 for l in lines), lines
PY

# CoMeDi: three conventions trained serially (each against the finished ones), final checkpoints
# only, then a cooperator on them.
"$goat" train pop --method comedi --members 3 --layout cramped_room --preset "$work/tiny.json" --seed 7 \
  --out "$work/comedi" > /dev/null 2> "$work/comedi.err" || fail "comedi population: $(tail -3 "$work/comedi.err")"
python3 - "$work/comedi" <<'PY' || fail "comedi population files"
import json, sys
d = sys.argv[1]
p = json.load(open(d + "/population.json"))
assert p["method"] == "comedi", p
assert [m["name"] for m in p["members"]] == ["comedi1_final", "comedi2_final", "comedi3_final"], p
for k, want in ((1, []), (2, ["comedi1"]), (3, ["comedi1", "comedi2"])):
    lines = [json.loads(l) for l in open("%s/runs/comedi%d/metrics.jsonl" % (d, k)) if '"iteration"' in l]
    train = [l for l in lines if "sparse_return" in l]
    assert train, lines
    if not want:
        assert all("best_match" not in l for l in train), train[0]
    else:
        for l in train:
            assert sorted(l["xp_returns"]) == want and l["best_match"] in want, l
            assert "mp_return" in l, l
PY
"$goat" train coop --pool "$work/comedi" --preset "$work/coop.json" --eval-pool "$work/sp" --iterations 1 --out "$work/comedi_coop" \
  > "$work/cc.out" 2> "$work/cc.err" || fail "comedi coop: $(tail -3 "$work/cc.err")"
grep -q '"method":"comedi"' "$work/cc.out" || fail "comedi coop output: $(cat "$work/cc.out")"
"$goat" train pop --method comedi --members 2 --held-out 1 --layout cramped_room --preset "$work/tiny.json" \
  --out "$work/bad" > /dev/null 2>&1; [[ $? == 2 ]] || fail "comedi with held-out members not refused"

# The VAE on the MEP pool, the SP population's held-out members as its test set; stopped after one
# epoch and resumed; then prior samples and a member's encoding, each played as a decoded partner.
"$goat" vae train --population "$work/mep" --test-population "$work/sp" --preset vae_smoke --epochs 1 \
  --out "$work/vae" > /dev/null 2> "$work/vae.err" || fail "vae train: $(tail -3 "$work/vae.err")"
"$goat" vae train --out "$work/vae" --resume > "$work/vae.out" 2> "$work/vae.err" || fail "vae resume: $(tail -3 "$work/vae.err")"
grep -q "resuming the VAE at epoch 1" "$work/vae.err" || fail "vae resume message: $(cat "$work/vae.err")"
python3 - "$work/vae" <<'PY' || fail "vae files"
import json, os, sys
d = sys.argv[1]
v = json.load(open(d + "/vae.json"))
assert v["train_episodes"] == 36 and v["test_episodes"] == 9, v  # 6 x 6 pairs x 1; 3 x 3 held-out pairs x 1
assert v["held_out_members"] == ["sp4_init", "sp4_mid", "sp4_final"], v
lines = [json.loads(l) for l in open(d + "/metrics.jsonl")]
assert [l["epoch"] for l in lines] == [0, 1], lines
assert all("test" in l for l in lines) and all(l["val"]["ll"] < 0 for l in lines), lines
assert abs(lines[1]["beta"] - 0.505) < 1e-9, lines[1]
sel = json.load(open(d + "/selection.json"))
for k, e in sel["kappa"].items():
    assert e["val_kl"] < float(k), (k, e)
    assert os.path.exists(os.path.join(d, "models", "ep_%04d" % e["epoch"], "vae.safetensors")), e
PY
"$goat" vae sample --vae "$work/vae" --kappa 100 --n 3 --eval-episodes 1 > "$work/sample.json" 2> "$work/vae.err" \
  || fail "vae sample: $(cat "$work/vae.err")"
"$goat" vae encode --vae "$work/vae" --kappa 100 --agent "$work/mep/members/mep1_final" --episodes 2 \
  --eval-episodes 1 > "$work/encode.json" 2> "$work/vae.err" || fail "vae encode: $(cat "$work/vae.err")"
python3 - "$work/sample.json" "$work/encode.json" <<'PY' || fail "vae sample/encode output"
import json, sys
s = json.load(open(sys.argv[1])); e = json.load(open(sys.argv[2]))
assert len(s["z"]) == 3 and all(len(z) == 4 for z in s["z"]) and len(s["self_play_return"]) == 3, s
assert len(e["z"]) == 4 and "decoded_self_play_return" in e and "agent_self_play_return" in e, e
PY

# Cooperators against decoded partners: GAMMA, GOAT (stopped and resumed) and MiniMax.
for m in gamma goat minimax; do
  "$goat" train $m --vae "$work/vae" --kappa 100 --preset "$work/coop.json" --eval-pool "$work/sp" --iterations 2 \
    --out "$work/$m" > /dev/null 2> "$work/$m.err" || fail "$m: $(tail -3 "$work/$m.err")"
  "$goat" train $m --out "$work/$m" --resume --iterations 1 > "$work/$m.out" 2> "$work/$m.err" \
    || fail "$m resume: $(tail -3 "$work/$m.err")"
done
python3 - "$work" <<'PY' || fail "gamma/goat/minimax run files"
import json, sys
w = sys.argv[1]
for m in ["gamma", "goat", "minimax"]:
    out = json.load(open(f"{w}/{m}.out"))
    assert out["method"] == m and out["iterations"] == 3 and out["eval_partners"] == ["sp4_mid", "sp4_final"], out
    lines = [json.loads(l) for l in open(f"{w}/{m}/metrics.jsonl") if '"eval"' not in l]
    assert [l["iteration"] for l in lines] == [1, 2, 3], lines
    c = json.load(open(f"{w}/{m}/checkpoints/it_000003/config.json"))
    assert c["algorithm"] == m, c
    if m == "gamma":
        assert "adversary" not in lines[0]
    else:
        a = lines[-1]["adversary"]
        assert len(lines[-1]["latents"]["z"]) == 2 and len(lines[-1]["latents"]["z"][0]) == 4, lines[-1]["latents"]
        assert (a["raw_regret"] is None) == (m == "minimax"), a
        sp = lines[-1]["partner_self_play_steps"]
        assert sp == (3 * 2 * 20 if m == "goat" else 0), sp
PY

"$goat" plot "$work/goat" > "$work/plot.json" 2> "$work/plot.err" || fail "plot of a GOAT run: $(cat "$work/plot.err")"
python3 - "$work/plot.json" <<'PY' || fail "GOAT plot output"
import json, os, sys
p = json.load(open(sys.argv[1]))
assert os.path.getsize(p["latents_png"]) > 1000 and os.path.getsize(p["png"]) > 1000, p
assert p["latent_mean_norm"]["prior"] > 0 and 0 <= p["latent_outside_prior_ball"]["last"] <= 1, p
PY

# Bad requests.
expect2() { "$@" > /dev/null 2> "$work/bad.err"; [[ $? == 2 ]] || fail "not refused: $*"; }
expect2 "$goat" train pop --method sp --layout cramped_room --preset "$work/tiny.json" --out "$work/sp"
expect2 "$goat" train pop --method mep --members 2 --held-out 2 --layout cramped_room --preset "$work/tiny.json" --out "$work/x1"
expect2 "$goat" train pop --method mep --members 1 --layout cramped_room --preset "$work/tiny.json" --out "$work/x2"
expect2 "$goat" train pop --method sp --layout cramped_room --preset smoke --out "$work/x3"
expect2 "$goat" train pop --method sp --layout no_such_kitchen --preset "$work/tiny.json" --out "$work/x4"
expect2 "$goat" train pop --out "$work/x5" --resume
expect2 "$goat" train pop --method sp --members 2 --held-out 2 --layout cramped_room --preset "$work/tiny.json" --out "$work/x6"
expect2 "$goat" train coop --preset "$work/coop.json" --out "$work/x7"
expect2 "$goat" train coop --pool "$work/mep" --preset "$work/coop.json" --out "$work/x8"
expect2 "$goat" train coop --pool "$work/sp" --preset "$work/coop.json" --eval-agent no_such_agent --out "$work/x9"
expect2 "$goat" train coop --pool "$work/nowhere" --preset "$work/coop.json" --out "$work/x10"
expect2 "$goat" vae train --population "$work/mep" --preset vae_smoke --out "$work/vae"
expect2 "$goat" vae train --population "$work/nowhere" --preset vae_smoke --out "$work/x11"
expect2 "$goat" vae train --population "$work/mep" --preset vae_nosuch --out "$work/x12"
expect2 "$goat" vae train --out "$work/x13" --resume
expect2 "$goat" vae sample --vae "$work/sp"
expect2 "$goat" vae sample --vae "$work/vae" --kappa 0.01
expect2 "$goat" vae encode --vae "$work/vae" --kappa 100 --agent "$work/nowhere"
expect2 "$goat" train goat --vae "$work/vae" --kappa 100 --preset "$work/coop.json" --out "$work/x14"
expect2 "$goat" train goat --vae "$work/nowhere" --preset "$work/coop.json" --eval-agent greedy --out "$work/x15"
expect2 "$goat" train gamma --vae "$work/vae" --kappa 0.01 --preset "$work/coop.json" --eval-agent greedy --out "$work/x16"
expect2 "$goat" train goat --vae "$work/vae" --kappa 100 --adversary nonsense --preset "$work/coop.json" --eval-agent greedy --out "$work/x17"
[[ ! -e "$work/x14/run.json" ]] || fail "a refused GOAT run left a run behind"
[[ ! -e "$work/x4/population_run.json" ]] || fail "a refused request left a population behind"
[[ ! -e "$work/x8/run.json" ]] || fail "a refused cooperator left a run behind"
echo "pop CLI: all checks passed"
