#!/usr/bin/env bash
# The GPU study (benchmarks/gpu_study.py): Prompt-DT and LPDT (SmolLM2-135M, all 30 layers, LoRA, classifier) on
# Cheetah-dir, ratio 1.0, bf16 autocast and fused AdamW, as many steps as fit, each evaluated at targets 700 and
# 1500 (20 episodes x eval seeds 0-2), in at most ~6.5 minutes on one H100: $OUT/gpu_study.json and gpu_study.log.
#
# It runs right after benchmarks/gpu_check.sh on the same warm machine. What it needs does not fit one device
# call (64 MiB), so, prepared here once:
#   bash benchmarks/gpu_wheels.sh                 # .whl/: gymnasium, mujoco, gguf ... (the image lacks them)
#   .venv/bin/python benchmarks/gpu_pack.py       # .gpu/: SmolLM2 without its token table, in two parts; the data
# then, back to back (the machine stays warm ~30 s between calls):
#   run(command="bash benchmarks/gpu_check.sh", carry=[".whl", ".gpu/lm0"], timeout_s=390)  # stages part 0
#   run(command="bash benchmarks/gpu_study.sh", carry=[".whl", ".gpu/lm1", ".gpu/data"], timeout_s=400)
# (about 13 device minutes with the machine's start: a session's 15 leave no room for a rerun of either.)
# If part 0 is not on the machine (it went cold between the calls), LPDT is left out and the JSON says why.
#
# CPU smoke test (minutes, no GPU; 1 LPDT layer, a few steps, 1 episode):
#   GPU_STUDY_DEVICE=cpu PYTHON=.venv/bin/python bash benchmarks/gpu_study.sh
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-$(mktemp -d)}
mkdir -p "$OUT"
LOG="$OUT/gpu_study.log"
: >"$LOG"
PY=${PYTHON:-python3}
DEV=${GPU_STUDY_DEVICE:-cuda}
DATA=${GPU_STUDY_DATA:-.gpu/data}
STAGE=${GPU_STUDY_STAGE:-/tmp/lpdt-stage}

if ! "$PY" -c "import gymnasium, mujoco, gguf" 2>/dev/null; then  # the device image lacks them
  if [ ! -d /tmp/lpdt-site ] && ls .whl/*.whl >/dev/null 2>&1; then
    "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/lpdt-site \
      .whl/*.whl >>"$LOG" 2>&1 || { echo "wheel install failed (see $LOG)"; exit 1; }
  fi
  export PYTHONPATH=/tmp/lpdt-site
fi
export PYTHONPATH="$PWD/src:$PWD${PYTHONPATH:+:$PYTHONPATH}"
export PYTHONUNBUFFERED=1 HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 MUJOCO_GL=disable

WORK=${GPU_STUDY_WORK:-/tmp/lpdt-gpu-study}  # runs and checkpoints stay on the machine; $OUT gets the small files
rm -rf "$WORK"
ARGS=(--data "$DATA" --out "$WORK")
LM_NOTE=""
if [ "$DEV" = cuda ]; then
  if [ -f "$STAGE/smollm2-body.gguf.0" ] && [ -f .gpu/lm1/smollm2-body.gguf.1 ]; then
    mkdir -p /tmp/lpdt-lm
    cat "$STAGE/smollm2-body.gguf.0" .gpu/lm1/smollm2-body.gguf.1 >/tmp/lpdt-lm/smollm2-body.gguf
    if (cd /tmp/lpdt-lm && sha256sum -c "$OLDPWD/.gpu/lm1/SHA256") >>"$LOG" 2>&1; then
      ARGS+=(--lm /tmp/lpdt-lm/smollm2-body.gguf)
    else
      LM_NOTE="SmolLM2's two parts do not join to the packed file (sha256): LPDT left out"
    fi
  else
    LM_NOTE="SmolLM2 part 0 is not in $STAGE (gpu_check.sh stages it; the machine went cold?) or part 1 was not carried: LPDT left out"
  fi
  [ -n "$LM_NOTE" ] && ARGS+=(--only prompt-dt)
  LIMIT=380
else
  ARGS+=(--smoke)
  LIMIT=900
fi
echo "=== gpu_study (limit ${LIMIT}s): ${ARGS[*]} ${LM_NOTE:+[$LM_NOTE]}" | tee -a "$LOG"
[ "$DEV" = cuda ] && nvidia-smi >>"$LOG" 2>&1
T0=$(date +%s)
timeout "$LIMIT" "$PY" benchmarks/gpu_study.py "${ARGS[@]}" >>"$LOG" 2>&1
RC=$?
echo "=== gpu_study: rc $RC in $(($(date +%s) - T0))s" | tee -a "$LOG"
for m in "$WORK"/runs/*/metrics.jsonl; do [ -f "$m" ] && cp "$m" "$OUT/$(basename "$(dirname "$m")")_metrics.jsonl"; done
"$PY" - "$OUT" "$RC" "$LM_NOTE" "$WORK" <<'PYEOF' 2>>"$LOG"
import json, sys
from pathlib import Path
out, rc, note, work = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3], Path(sys.argv[4])
f = work / "gpu_study.json"
s = json.loads(f.read_text()) if f.is_file() else {"models": {}}
s.update(rc=rc, lm_note=note or None)
(out / "gpu_study.json").write_text(json.dumps(s, indent=1))
print(json.dumps({"rc": rc, "gpu": s.get("gpu"), "lm_note": note or None, "models": {
    k: {kk: v.get(kk) for kk in ("steps", "steps_per_s", "tokens_per_s", "mfu", "eval_700", "eval_1500")}
    for k, v in s["models"].items()}}, indent=1, default=str)[:6000])
PYEOF
exit $RC
