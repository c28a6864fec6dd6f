#!/usr/bin/env bash
# Starts `goat serve --study` with a short test study on a free loopback port, lets three
# simulated participants complete it in Debian chromium (study_test.mjs), then checks the
# export holds every step. Usage: run_e2e_study.sh GOAT_BINARY OUT_DIR
set -euo pipefail
goat="$1"
out="$2"
here="$(cd "$(dirname "$0")" && pwd)"
rm -rf "$out"
mkdir -p "$out"
if [ ! -x /usr/bin/chromium ] && [ -z "${CHROMIUM:-}" ]; then
  echo "e2e: /usr/bin/chromium is missing (Debian package chromium; make test installs it)" >&2
  exit 1
fi
[ -d "$here/node_modules/playwright-core" ] || { echo "e2e: playwright-core is missing (make test installs it)" >&2; exit 1; }
# Two rounds of 10 s (100 steps of 100 ms), a 3-s practice round, a quiz and final questions.
cat > "$out/e2e.json" <<JSON
{"id": "e2e", "title": "Cooking together (test)",
 "prolific": {"study_id": "E2E", "completion_codes": {"complete": "E2E-DONE"}},
 "consent": "# Consent\n\nThis is a **test** study.",
 "instructions": [{"title": "Moving", "text": "Arrows move, space interacts.", "image": "space-arrows.png"},
                  {"title": "Cooking", "text": "A full pot starts cooking by itself.", "image": "onions-cooking.png"}],
 "quiz": [{"id": "cook", "text": "How does a pot start cooking?", "choices": ["I press space", "By itself when full"], "correct": "By itself when full", "instruction_page": 1}],
 "background_questions": [{"id": "gaming", "type": "choice", "text": "How often do you play video games?", "choices": ["Never", "Weekly", "Daily"]}],
 "final_questions": [{"id": "attention", "type": "likert", "text": "Please select 'Disagree' here.", "attention_expect": "Disagree"},
                     {"id": "comments", "type": "text", "text": "Comments", "required": false}],
 "layouts": [{"name": "cramped_room", "quota": 10}],
 "agents": [{"type": "typeone", "pattern": "greedy", "seeds": [1, 2]}, {"type": "typetwo", "pattern": "greedy:hl_temp=2", "seeds": [1]}],
 "rounds": {"steps": 100, "practice": {"layout": "cramped_room", "partner": "stay", "steps": 30, "repeat_if_no_soup": false}},
 "tick_ms": 100, "countdown_ms": 1000, "seed_base": 5}
JSON
# All three browsers share 127.0.0.1 (like participants behind one institutional address).
echo '{"max_connections_per_ip": 64}' > "$out/server.json"
log="$out/server.log"
"$goat" serve --port 0 --config "$out/server.json" --study "$out/e2e.json" --db "$out/goat.db" --replays "$out/replays" 2> "$log" &
pid=$!
trap 'kill $pid 2>/dev/null || true; wait $pid 2>/dev/null || true' EXIT
port=""
for _ in $(seq 100); do
  port="$(sed -n 's|.*listening on http://127.0.0.1:\([0-9]*\)/.*|\1|p' "$log")"
  [ -n "$port" ] && break
  sleep 0.1
done
[ -n "$port" ] || { echo "e2e: server did not start" >&2; cat "$log" >&2; exit 1; }
node "$here/study_test.mjs" "http://127.0.0.1:$port" "$out"
"$goat" study export --db "$out/goat.db" --study e2e --out "$out/export" > "$out/export.json"
steps="$(sed -n 's/^  "steps": \([0-9]*\).*/\1/p' "$out/export.json")"
# 3 participants × (30 practice + 2 × 100) steps.
if [ "$steps" != "690" ]; then
  echo "e2e study: the export holds $steps steps, expected 690" >&2
  cat "$out/export.json" >&2
  exit 1
fi
"$goat" import-human-data "$out/export/trials.jsonl" --out "$out/reimported.jsonl" > "$out/import.json"
"$goat" study report --db "$out/goat.db" --study e2e --reference typeone --out "$out/analysis" > "$out/report.json"
grep -q '| typeone | 3 |' "$out/analysis/summary.md" || { echo "e2e study: the report lacks the per-type table" >&2; cat "$out/analysis/summary.md" >&2; exit 1; }
[ -s "$out/analysis/scores_cramped_room.png" ] || { echo "e2e study: no score plot" >&2; exit 1; }
echo "e2e study ok: 3 participants completed; export: $steps steps; re-imported with goat import-human-data"
