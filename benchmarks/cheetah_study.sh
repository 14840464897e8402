#!/usr/bin/env bash
# The Cheetah study, resumable piece by piece (every step skips what is already done):
#   0. cells already finished and committed under results/cheetah-cpu/ are restored into runs/ (done)
#   1-2. the sweep configs/sweeps/cheetah_cpu.yaml (SWEEP=FILE for another sweep file of the study,
#      e.g. its InfoNCE arm configs/sweeps/cheetah_cpu_infonce.yaml, or fidelity round two's
#      configs/sweeps/cheetah_cpu_r2.yaml; runs/<sweep name>/ and results/<sweep name>/), which first collects the data of the families it
#      runs (= configs/cpu/cheetah_{dir,vel}_data.yaml); extra arguments go to `lpdt sweep`, e.g.
#      sweep.only=family=cheetah_dir
#   3. every finished Cheetah-dir cell evaluated again at the family's target 1500 (eval/last_target1500.json;
#      the sweep's own evaluation uses 700, which fits the CPU data)
#   3b. every finished Meta-DT cell evaluated for the sweep at eval.target=dataset_max (round two) evaluated
#      again at the study's fixed target (700 on Cheetah-dir, 0 on Cheetah-vel; eval/last_target700.json,
#      last_target0.json): the target's effect on the same checkpoint
#   4. the small files of every run copied to results/cheetah-cpu/ (scripts/export_results.sh)
#   5. the report of results/cheetah-cpu (tables, rliable aggregates, plots under docs/img/cheetah-cpu/)
#      to results/cheetah-cpu/report.md and report_target1500.md
# Usage: [SWEEP=FILE] benchmarks/cheetah_study.sh [KEY=VALUE ...]      (LPDT=path/to/lpdt to pick the binary;
#   STUDY_ROOT=DIR to work in another checkout, e.g. a frozen copy of this script running on a live one)
set -euo pipefail
cd "${STUDY_ROOT:-$(dirname "$0")/..}"
lpdt=${LPDT:-.venv/bin/lpdt}
sweep=${SWEEP:-configs/sweeps/cheetah_cpu.yaml}
# the sweep's name names the runs folder and the results folder (cheetah-cpu, cheetah-cpu-r2, ...)
py="$(dirname "$(command -v "$lpdt")")/python"   # the Python of lpdt's own environment
study=$("$py" -c "import sys; from lpdt.sweep import load_sweep; print(load_sweep(sys.argv[1]).name)" "$sweep")
runs=runs/$study
out=results/$study
# cells finished in an earlier session (on any machine) are committed under results/: their small files
# are all a finished cell needs, so they count as done here and are not trained again
if [ -d "$out" ]; then
  for r in "$out"/*/; do
    r=${r%/}
    if [ -f "$r/config.yaml" ] && [ ! -e "$runs/$(basename "$r")" ]; then mkdir -p "$runs" && cp -r "$r" "$runs/"; fi
  done
fi
"$lpdt" sweep -c "$sweep" "$@"
for run in "$runs"/*_cheetah_dir_*/; do
  run=${run%/}
  # a committed cell restored without its checkpoints (results/ keeps none) cannot be evaluated again: skipped
  if [ -f "$run/eval/last.json" ] && [ ! -f "$run/eval/last_target1500.json" ] && [ -f "$run/checkpoints/last.json" ]; then
    "$lpdt" eval "$run" eval.target=1500 eval.label=target1500
  fi
done
for run in "$runs"/meta-dt_*/; do
  run=${run%/}
  case "$run" in *_cheetah_dir_*) t=700 ;; *_cheetah_vel_*) t=0 ;; *) continue ;; esac
  if [ -f "$run/eval/last.json" ] && [ -f "$run/checkpoints/last.json" ] \
     && grep -q '"target": "dataset_max"' "$run/eval/last.json" \
     && [ ! -f "$run/eval/last_target$t.json" ]; then
    "$lpdt" eval "$run" eval.target=$t eval.label=target$t
  fi
done
scripts/export_results.sh "$runs" "$out"
"$lpdt" report --runs-dir "$out" --table all --plots "docs/img/$study" > "$out/report.md"
"$lpdt" report --runs-dir "$out" --table all --checkpoint last_target1500 > "$out/report_target1500.md" || true
echo "study $study: results in $out (report.md), plots in docs/img/$study"
