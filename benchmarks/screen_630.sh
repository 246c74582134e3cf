#!/usr/bin/env bash
# Issue 46's compute on the 630-demonstration build, step by step; every step resumes where a kill left it
# (rerun the script). On a 2-core machine: build ~75 min, held-out build ~8 min, stage 1 ~26 min, then the
# System 1 candidates two at a time (one thread each).
#   bash benchmarks/screen_630.sh [CANDIDATES_A] [CANDIDATES_B]
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
export MUJOCO_GL=${MUJOCO_GL:-egl} HF_HUB_OFFLINE=1
DATA=outputs/data/toolhit64_630 EVAL=outputs/data/toolhit64_eval OUT=outputs/benchmark630
JSON=benchmarks/results/screen_system1.json
A=${1:-default,drift} B=${2:-shift4,no_image}

.venv/bin/forge-build-sim --tools all --settings 1,2,3 --episodes 30 --image-size 64 --root $DATA --repo-id local/toolhit64_630
# the held-out episodes of the planner table (seeds no training build holds), while stage 1 trains
.venv/bin/forge-build-sim --tools all --settings 1,2,3 --episodes 2 --image-size 64 --seed-offset 50000 \
  --root $EVAL --repo-id local/toolhit64_eval --mppi-threads 1 > outputs/build_eval.log 2>&1 &
EVAL_PID=$!
$PY benchmarks/screen_system1.py --dataset $DATA --out $OUT --json $JSON --stage1-only
wait $EVAL_PID
# two screens share the machine and the JSON (disjoint candidates), one thread each
OMP_NUM_THREADS=1 $PY benchmarks/screen_system1.py --dataset $DATA --out $OUT --json $JSON --candidates "$A" > outputs/screen_a.log 2>&1 &
SA=$!
OMP_NUM_THREADS=1 $PY benchmarks/screen_system1.py --dataset $DATA --out $OUT --json $JSON --candidates "$B" > outputs/screen_b.log 2>&1 &
SB=$!
wait $SA $SB
# System 2 of this stage 1 against copying x_t, with the image ablations (the System 2 Table 1 acts on)
.venv/bin/forge-benchmark --dataset $DATA --out $OUT --table planner --planner-dataset $EVAL --steps 8000
