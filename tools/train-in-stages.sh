#!/usr/bin/env bash
# Runs a long `goat reproduce` pipeline in jobs of at most STOP minutes and commits its results/
# tree after each job, so a machine that ends every process (a 3-hour cluster limit, a preempted
# instance) loses at most one job's work; a fresh clone continues with the same command.
#
#   tools/train-in-stages.sh [--goat BIN] [--stop-after MIN] [--until HH:MM] -- reproduce overcooked --layout L --preset fast --out results/overcooked/L/fast …
#
# BIN defaults to a copy of build/goat (so rebuilding does not disturb the run); the pipeline runs
# at nice 19. --until stops starting new jobs after that wall-clock time. Exit: 0 when the pipeline
# finished, 3 when it stopped at --until, another status when a job failed.
set -uo pipefail
cd "$(dirname "$0")/.."
goat="" stop=25 until=""
while [[ $# -gt 0 && "$1" != "--" ]]; do
  case "$1" in
    --goat) goat="$2"; shift 2 ;;
    --stop-after) stop="$2"; shift 2 ;;
    --until) until="$2"; shift 2 ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
done
[[ "${1:-}" == "--" ]] && shift
[[ $# -gt 0 ]] || { echo "usage: $0 [--goat BIN] [--stop-after MIN] [--until HH:MM] -- reproduce overcooked ... --out DIR" >&2; exit 2; }
if [[ -z "$goat" ]]; then
  goat="$(mktemp -d)/goat"
  cp build/goat "$goat"
fi
out=""
for ((i = 1; i <= $#; i++)); do [[ "${!i}" == "--out" ]] && { j=$((i + 1)); out="${!j}"; }; done
[[ -n "$out" ]] || { echo "the goat command needs --out" >&2; exit 2; }
commit() {
  # Another process may hold the index for a moment: retry.
  for _ in 1 2 3 4 5 6 7 8 9 10; do
    git add -A -- "$out" 2> /dev/null
    if git diff --cached --quiet -- "$out"; then return 0; fi
    if git commit -q -m "results: $out ($1)" -- "$out"; then return 0; fi
    sleep 3
  done
  echo "could not commit $out" >&2
}
while :; do
  if [[ -n "$until" && "$(date +%H:%M)" > "$until" ]]; then echo "past $until: not starting another job" >&2; exit 3; fi
  nice -n 19 "$goat" "$@" --stop-after "$stop" > /tmp/train-in-stages.$$.out
  rc=$?
  commit "$(python3 -c 'import json,sys; j=json.load(open(sys.argv[1])); print("stopped at " + j["at"] if j.get("stopped") else "finished")' /tmp/train-in-stages.$$.out 2> /dev/null || echo "exit $rc")"
  [[ $rc == 3 ]] && continue
  exit $rc
done
