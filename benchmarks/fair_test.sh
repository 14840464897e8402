#!/usr/bin/env bash
# The fair test of LPDT, resumable piece by piece; each piece skips what is done:
#   tune-dir | tune-vel: the tuning grid configs/sweeps/tune_cheetah_{dir,vel}_cpu.yaml (Prompt-DT and
#     LPDT-Classifier, lr {1e-4, 3e-4, 1e-3} x warm-up {200, 2000}, 3 seeds): cells committed under
#     results/<name>/ are restored into runs/<name>/ (done), the rest trained by `lpdt tune` (two cells at a time,
#     one torch thread each), then the small files exported to results/<name>/ and the picks written to
#     results/<name>/tune.json (from the committed cells: what the budget study reads)
#   budget: configs/sweeps/budget_cheetah_dir_cpu.yaml at the Cheetah-dir picks (20,000 steps, eval.steps), then a
#     second evaluation of every evaluated step at target 1500 (eval/<step>_target1500.json), export, report
# Usage: [STUDY_ROOT=DIR] [LPDT=path/to/lpdt] benchmarks/fair_test.sh PIECE... [KEY=VALUE ...]
#   (STUDY_ROOT: a frozen checkout to run from, so that the code under a running cell never changes)
set -euo pipefail
cd "${STUDY_ROOT:-$(dirname "$0")/..}"
lpdt=${LPDT:-.venv/bin/lpdt}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
pieces=() over=()
for a in "$@"; do case "$a" in *=*) over+=("$a") ;; *) pieces+=("$a") ;; esac; done
[ ${#pieces[@]} -gt 0 ] || { echo "usage: $0 tune-dir|tune-vel|budget ... [KEY=VALUE ...]" >&2; exit 2; }
restore() {  # committed cells count as done: their small files are all a finished cell needs
  local out=results/$1 runs=runs/$1
  [ -d "$out" ] || return 0
  for r in "$out"/*/; do
    r=${r%/}
    if [ -f "$r/config.yaml" ] && [ ! -e "$runs/$(basename "$r")" ]; then mkdir -p "$runs" && cp -r "$r" "$runs/"; fi
  done
}
for piece in "${pieces[@]}"; do
  case "$piece" in
    tune-dir|tune-vel)
      file=configs/sweeps/tune_cheetah_${piece#tune-}_cpu.yaml name=tune-cheetah-${piece#tune-}-cpu
      restore "$name"
      "$lpdt" tune -c "$file" "${over[@]}" || true   # a failed cell must not lose the others' export
      scripts/export_results.sh "runs/$name" "results/$name"
      "$lpdt" tune -c "$file" --pick runs_dir=results ;;
    budget)
      file=configs/sweeps/budget_cheetah_dir_cpu.yaml name=budget-cheetah-dir-cpu
      restore "$name"
      "$lpdt" sweep -c "$file" "${over[@]}" || true
      for run in runs/$name/*/; do
        run=${run%/}
        for ev in "$run"/eval/*.json; do
          step=$(basename "$ev" .json)
          case "$step" in last|[0-9]*) ;; *) continue ;; esac
          case "$step" in *_*) continue ;; esac
          [ -f "$run/eval/${step}_target1500.json" ] || \
            "$lpdt" eval "$run" eval.checkpoint="$step" eval.target=1500 eval.label=target1500
        done
      done
      scripts/export_results.sh "runs/$name" "results/$name"
      "$lpdt" report --runs-dir "results/$name" --table all --plots "docs/img/$name" > "results/$name/report.md" ;;
    *) echo "unknown piece $piece (tune-dir, tune-vel, budget)" >&2; exit 2 ;;
  esac
done
