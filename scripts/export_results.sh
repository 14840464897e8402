#!/usr/bin/env bash
# Copy the small result files of every run under RUNS_DIR to DEST, so a study's tables and plots
# regenerate from the repository alone (`lpdt report --runs-dir DEST`): config.yaml, run.json,
# params.json, metrics.jsonl and eval/*.json of every *evaluated* run (a run still training is
# skipped: without its checkpoints, which are never exported, it could not be resumed elsewhere; so is
# a run training on to a longer budget, whose eval/last.json is of an earlier step than its train.steps).
#   scripts/export_results.sh runs/cheetah-cpu results/cheetah-cpu
set -euo pipefail
if [ $# -ne 2 ]; then echo "usage: $0 RUNS_DIR DEST" >&2; exit 2; fi
src=$1 dest=$2
[ -d "$src" ] || { echo "error: no runs folder $src" >&2; exit 2; }
n=0 skipped=0 training_on=0
# train.steps of a run's config.yaml, and the step its eval/last.json evaluated (empty where it records none)
budget() { awk '/^train:/{t=1; next} /^[^ ]/{t=0} t && /^  steps:/{print $2; exit}' "$1/config.yaml"; }
evaluated() { python3 -c 'import json, sys; print(json.load(open(sys.argv[1])).get("step") or "")' "$1/eval/last.json"; }
for run in "$src"/*/; do
  run=${run%/}
  [ -f "$run/config.yaml" ] || continue
  if ! compgen -G "$run/eval/*.json" > /dev/null; then skipped=$((skipped + 1)); continue; fi
  if [ -f "$run/eval/last.json" ]; then
    want=$(budget "$run") got=$(evaluated "$run")
    if [ -n "$want" ] && [ -n "$got" ] && [ "$got" -lt "$want" ]; then training_on=$((training_on + 1)); continue; fi
  fi
  out="$dest/$(basename "$run")"
  mkdir -p "$out"
  for f in config.yaml run.json params.json metrics.jsonl; do
    if [ -f "$run/$f" ]; then cp "$run/$f" "$out/$f.tmp" && mv "$out/$f.tmp" "$out/$f"; fi
  done
  mkdir -p "$out/eval"
  for f in "$run"/eval/*.json; do cp "$f" "$out/eval/.tmp" && mv "$out/eval/.tmp" "$out/eval/$(basename "$f")"; done
  n=$((n + 1))
done
echo "exported the small files of $n evaluated run(s) from $src to $dest ($skipped not evaluated yet, $training_on training on to a longer budget: skipped)"
