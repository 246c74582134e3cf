#!/usr/bin/env bash
# FORGE's first learning result on ToolHit: both stages with the CPU preset, then lerobot-eval on the
# paper's unseen tools. Usage (after forge-build-sim has built DATA):
#   bash scripts/learning_result.sh [DATA=outputs/toolhit] [OUT=outputs/learning] [STEPS=800] [EPISODES=10]
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
cd "$ROOT"
DATA="${1:-outputs/toolhit}"; OUT="${2:-outputs/learning}"; STEPS="${3:-800}"; EPISODES="${4:-10}"
REPO="local/toolhit"
[ -f "$DATA/meta/toolhit_splits.json" ] || { echo "error: $DATA is not a forge-build-sim dataset (no meta/toolhit_splits.json)" >&2; exit 1; }
BIN="$VENV/bin"
SEEN=$("$PYTHON_BIN" -c "import json,sys; print(json.load(open(sys.argv[1]))['stage2_actions_seen_tools'])" "$DATA/meta/toolhit_splits.json" | tr -d ' ')
CPU=$("$PYTHON_BIN" -c "from lerobot_forge.presets import train_flags; print(' '.join(f for f in train_flags('cpu', 'keypoints') if not f.startswith('--steps')))")
COMMON="--dataset.repo_id=$REPO --dataset.root=$DATA --policy.type=forge --policy.device=cpu --policy.push_to_hub=false \
  --num_workers=1 --wandb.enable=false --steps=$STEPS --save_freq=$STEPS --log_freq=50 $CPU"
mkdir -p "$OUT"
set -x
[ -f "$OUT/stage1/checkpoints/last/pretrained_model/model.safetensors" ] || \
  "$BIN/lerobot-train" $COMMON --policy.stage=keypoints --output_dir="$OUT/stage1" > "$OUT/stage1.log" 2>&1
[ -f "$OUT/stage2/checkpoints/last/pretrained_model/model.safetensors" ] || \
  "$BIN/lerobot-train" $COMMON --policy.stage=actions --dataset.episodes="$SEEN" \
    --policy.keypoint_model_path="$OUT/stage1/checkpoints/last/pretrained_model" --output_dir="$OUT/stage2" > "$OUT/stage2.log" 2>&1
rm -rf "$OUT/eval"
"$BIN/lerobot-eval" --policy.path="$OUT/stage2/checkpoints/last/pretrained_model" --policy.device=cpu \
  --env.type=toolhit --env.tools='[scoop,shoe,book]' --env.settings='[1,2,3]' \
  --eval.n_episodes="$EPISODES" --eval.batch_size=5 --eval.use_async_envs=false --output_dir="$OUT/eval" > "$OUT/eval.log" 2>&1
set +x
"$PYTHON_BIN" - "$OUT/eval/eval_info.json" <<'PY'
import json, sys
info = json.load(open(sys.argv[1]))
rows = {}
for t in info["per_task"]:
    s = t["metrics"]["successes"]
    rows.setdefault(t["task_group"], {})[t["task_id"]] = sum(s) / len(s)
print(f"{'tool':8s} {'S01':>5s} {'S02':>5s} {'S03':>5s} {'avg':>5s}")
for tool, r in rows.items():
    print(f"{tool:8s} " + " ".join(f"{r[k]:5.2f}" for k in sorted(r)) + f" {sum(r.values()) / len(r):5.2f}")
print(f"overall  {info['overall']['pc_success'] / 100:.2f} over {info['overall']['n_episodes']} episodes")
PY
