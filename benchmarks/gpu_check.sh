#!/usr/bin/env bash
# The GPU check: one prepared script, at most ~6 minutes on one H100 (each part has
# its own time limit), writing $OUT/gpu_check.json (the summary) and $OUT/gpu_check.log (all output).
#
#   (1) pytest -m gpu — tests/gpu (bf16 autocast training on CUDA, fused AdamW, torch.compile, CUDA
#       resume reproducing the loss curve, the SAC ensemble, batched fast/plain eval on CUDA) and
#       the CUDA resume test of tests/train/test_loop.py;
#   (2) training throughput at the paper's batch (8 x 45 sequences, K* = 5, K = 20): Prompt-DT and
#       LPDT on a GPT-2-124M-shaped backbone (random weights, LoRA r 16), eager and torch.compile,
#       bf16 autocast, fused AdamW: steps/s, tokens/s, MFU against the card's bf16 peak
#       (benchmarks/train_speed.py);
#   (3) evaluation: 100 Cheetah-vel episodes (5 test tasks x 20) batched, fast and plain, wall time
#       against the paper's 7.33 s for 5 episodes; Point-robot too (benchmarks/eval_speed.py).
#
# On the device machine (no internet): carry the wheels that its image lacks (gymnasium,
# farama-notifications, mujoco and its glfw / PyOpenGL) in .whl/ — made here once with
# `bash benchmarks/gpu_wheels.sh` — and run from the repository root:
#
#   run(command="bash benchmarks/gpu_check.sh", carry=[".whl", ".gpu/lm0"], timeout_s=420)
#
# (.gpu/lm0 is part 0 of SmolLM2 for benchmarks/gpu_study.sh, which runs right after; see its header.)
#
# CPU smoke test of every part (seconds to minutes, no GPU): GPU_CHECK_DEVICE=cpu bash benchmarks/gpu_check.sh
set -uo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-$(mktemp -d)}
mkdir -p "$OUT"
LOG="$OUT/gpu_check.log"
: >"$LOG"
PY=${PYTHON:-python3}
DEV=${GPU_CHECK_DEVICE:-cuda}
START=$(date +%s)

if ! "$PY" -c "import gymnasium, mujoco" 2>/dev/null && ls .whl/*.whl >/dev/null 2>&1; then  # the device lacks them
  "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/lpdt-site \
    .whl/*.whl >>"$LOG" 2>&1 || { echo "wheel install failed (see $LOG)"; exit 1; }
  export PYTHONPATH=/tmp/lpdt-site
fi
export PYTHONPATH="$PWD/src:$PWD${PYTHONPATH:+:$PYTHONPATH}"
export PYTHONUNBUFFERED=1 HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 MUJOCO_GL=egl
# benchmarks/gpu_study.sh runs next on this machine: leave it SmolLM2's part 0 (carried here as .gpu/lm0)
if [ -d .gpu/lm0 ]; then mkdir -p /tmp/lpdt-stage && cp .gpu/lm0/* /tmp/lpdt-stage/; fi

declare -A RC SECS
part() {  # part NAME LIMIT_S CMD...: run with a time limit, log everything, record rc and seconds
  local name=$1 limit=$2
  shift 2
  echo "=== $name (limit ${limit}s): $*" | tee -a "$LOG"
  local t0
  t0=$(date +%s)
  timeout "$limit" "$@" >>"$LOG" 2>&1
  RC[$name]=$?
  SECS[$name]=$(($(date +%s) - t0))
  echo "=== $name: rc ${RC[$name]} in ${SECS[$name]}s" | tee -a "$LOG"
}

if [ "$DEV" = cuda ]; then
  PYTEST_ENV=()
  PYTEST_K=()
  TRAIN=(--device cuda --steps 20 --repeats 2 --batch-per-task 8 --lpdt-layers 12)
  EVAL=(--device cuda --episodes 20 --repeats 2)
  # 360 s at most: with gpu_study.sh's 420 s and one machine start, inside a session's 15 device minutes
  LIM_ENV=30 LIM_TEST=150 LIM_TRAIN=45 LIM_COMPILE=75 LIM_EVAL=25 LIM_EVAL_CH=35
else  # smoke: the same commands, tiny, on the CPU (torch.compile and the 1,200-step SAC left out)
  PYTEST_ENV=(env LPDT_GPU_TEST_DEVICE=cpu)
  PYTEST_K=(-k "not compiled and not sac_ensemble")
  TRAIN=(--device cpu --steps 2 --repeats 1 --batch-per-task 2 --tasks 3 --lpdt-layers 1)
  EVAL=(--device cpu --episodes 2 --repeats 1)
  LIM_ENV=60 LIM_TEST=280 LIM_TRAIN=200 LIM_COMPILE=0 LIM_EVAL=100 LIM_EVAL_CH=100
fi

part env "$LIM_ENV" "$PY" -c "import torch, transformers, gymnasium, mujoco; print('torch', torch.__version__, 'cuda',
torch.cuda.is_available(), torch.cuda.get_device_name(0) if torch.cuda.is_available() else '-', 'transformers',
transformers.__version__, 'gymnasium', gymnasium.__version__, 'mujoco', mujoco.__version__)"
[ "$DEV" = cuda ] && nvidia-smi >>"$LOG" 2>&1
part pytest "$LIM_TEST" "${PYTEST_ENV[@]}" "$PY" -m pytest -q -m gpu -p no:cacheprovider tests/gpu \
  tests/train/test_loop.py "${PYTEST_K[@]}" --junitxml="$OUT/pytest.xml"
part train_eager "$LIM_TRAIN" "$PY" benchmarks/train_speed.py --models pdt,lpdt-gpt2 "${TRAIN[@]}" \
  --json "$OUT/train_eager.json"
if [ "$LIM_COMPILE" -gt 0 ]; then
  part train_compile "$LIM_COMPILE" "$PY" benchmarks/train_speed.py --models lpdt-gpt2 "${TRAIN[@]}" \
    --steps 10 --repeats 1 --compile --json "$OUT/train_compile.json"
fi
part eval_point_robot "$LIM_EVAL" "$PY" benchmarks/eval_speed.py --families point_robot "${EVAL[@]}" \
  --json "$OUT/eval_point_robot.json"
part eval_cheetah_vel "$LIM_EVAL_CH" "$PY" benchmarks/eval_speed.py --families cheetah_vel "${EVAL[@]}" \
  --no-one-at-a-time --json "$OUT/eval_cheetah_vel.json"  # 100 episodes; batch-1 forwards would take minutes

RCS=$(for k in "${!RC[@]}"; do printf '"%s": [%s, %s], ' "$k" "${RC[$k]}" "${SECS[$k]}"; done)
"$PY" - "$OUT" "$DEV" "$(($(date +%s) - START))" "{${RCS%, }}" <<'EOF' 2>>"$LOG"
import json, sys, xml.etree.ElementTree as ET
from pathlib import Path

out, dev, wall, parts = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3]), json.loads(sys.argv[4])
summary = {"device": dev, "wall_s": wall, "parts": {k: {"rc": v[0], "s": v[1]} for k, v in parts.items()}}
try:
    import torch
    summary["gpu"] = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
except Exception as e:  # noqa: BLE001
    summary["gpu"] = f"unknown ({e})"
x = out / "pytest.xml"
if x.is_file():
    s = ET.parse(x).getroot()
    s = s if s.tag == "testsuite" else s.find("testsuite")
    summary["pytest"] = {k: int(s.get(k, 0)) for k in ("tests", "failures", "errors", "skipped")}
    summary["pytest"]["failed"] = [c.get("name") for c in s.iter("testcase")
                                   if c.find("failure") is not None or c.find("error") is not None]
for name in ("train_eager", "train_compile", "eval_point_robot", "eval_cheetah_vel"):
    f = out / f"{name}.json"
    if f.is_file():
        summary[name] = json.loads(f.read_text())
ev = {r["family"]: r for k in ("eval_point_robot", "eval_cheetah_vel") for r in summary.get(k, [])}
if "cheetah_vel" in ev:
    r = ev["cheetah_vel"]
    summary["cheetah_vel_eval"] = {
        "episodes": r["envs"], "fast_wall_s": r["results"]["fast"]["wall_s"],
        "plain_wall_s": r["results"]["plain"]["wall_s"], "paper_s_for_5_episodes": 7.33,
    }
(out / "gpu_check.json").write_text(json.dumps(summary, indent=2))
print(json.dumps({k: summary.get(k) for k in ("device", "gpu", "wall_s", "parts", "pytest", "cheetah_vel_eval")},
                 indent=1))
EOF
