#!/usr/bin/env bash
# Train a mask-conditioned Diffusion Policy on an `ace record` dataset with LeRobot's own
# training entry point (`lerobot-train`), sized for a small CPU (docs/datasets.md). The
# checkpoint it writes (OUT/checkpoints/last/pretrained_model) runs in ACE as
# `[policy] kind = "diffusion"` (configs/sim-formula-dp.toml).
#
# Usage: tools/lerobot/train_mask_policy.sh DATASET_DIR OUT_DIR [STEPS]
# Env:   IMAGES (mask: the paper's mask-only policy; "mask,front" for mask + RGB),
#        N_OBS (1), RESIZE ([72,96]: height, width inside the policy; "none" keeps the stored
#        size), BATCH (64), LR (2e-4), DOWN_DIMS ([64,128,256]), SAVE_FREQ (STEPS/4),
#        SEED (1000), WARMUP (100: LeRobot's 500 warm-up steps would be half of a short CPU
#        run), DEVICE (cpu), WORKERS (0), TRAINER (memory: tools/lerobot/train_in_memory.py,
#        LeRobot's training step on frames decoded once; lerobot-train: LeRobot's own loop,
#        2.3× slower per step here because its loader decodes 38 PNGs per sample),
#        IMAGE_STATS (dataset: normalise each camera with the dataset's own mean and std;
#        imagenet: LeRobot's default, ImageNet's, which only fits ImageNet-pretrained encoders),
#        STATE_NOISE (0: the standard deviation of Gaussian noise added to each training batch's
#        observation.state, in its units: degrees, gripper 0-100; only TRAINER=memory),
#        AMP (false; true: the forward pass in bfloat16 under torch's autocast, LeRobot's
#        `--policy.use_amp`; the weights and checkpoint stay float32),
#        INIT_FROM (a checkpoint's pretrained_model directory: fine-tune its weights, through
#        LeRobot's `--policy.path`, instead of starting from scratch; the shape keys above
#        must match it)
#
# No ImageNet weights (they cannot be fetched here): the ResNet-18 encoders start from scratch
# with GroupNorm, as LeRobot's own PushT recipe does. Horizon 16, 8 actions per chunk executed:
# the paper's receding-horizon shape at 30 Hz. Why one observation step and 72×96 by default:
# on 2 cores the ResNet is most of a step's time and scales with images × pixels; 72×96 is the
# smallest size whose ResNet-18 feature map is still 3×3 for the spatial softmax (48×64 gives
# 2×2). Measured costs are in docs/benchmarks.md.
set -euo pipefail
REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
DATASET="${1:?usage: train_mask_policy.sh DATASET_DIR OUT_DIR [STEPS]}"
OUT="${2:?usage: train_mask_policy.sh DATASET_DIR OUT_DIR [STEPS]}"
STEPS="${3:-1000}"
IMAGES="${IMAGES:-mask}"
N_OBS="${N_OBS:-1}"
RESIZE="${RESIZE:-[72,96]}"
BATCH="${BATCH:-64}"
LR="${LR:-2e-4}"
DEVICE="${DEVICE:-cpu}"
DOWN_DIMS="${DOWN_DIMS:-[64,128,256]}"
SAVE_FREQ="${SAVE_FREQ:-$(( STEPS / 4 > 0 ? STEPS / 4 : 1 ))}"
SEED="${SEED:-1000}"
WARMUP="${WARMUP:-100}"
WORKERS="${WORKERS:-0}"
TRAINER="${TRAINER:-memory}"
IMAGE_STATS="${IMAGE_STATS:-dataset}"
STATE_NOISE="${STATE_NOISE:-0}"
AMP="${AMP:-false}"
HORIZON=16
N_ACTION=8
VENV="$REPO_ROOT/.lerobot-venv"
[[ -x "$VENV/bin/lerobot-train" ]] || bash "$REPO_ROOT/tools/setup-lerobot.sh" >/dev/null
[[ -f "$DATASET/meta/info.json" ]] || { echo "error: $DATASET/meta/info.json: not a LeRobot dataset (make one with \`ace record\`)" >&2; exit 2; }

# The policy's inputs: the state and the chosen cameras, with the shapes the dataset declares
# (LeRobot would otherwise feed every image feature of the dataset to the policy).
INPUTS="$("$VENV/bin/python" - "$DATASET/meta/info.json" "$IMAGES" <<'PY'
import json, sys
features = json.load(open(sys.argv[1]))["features"]
inputs = {"observation.state": {"type": "STATE", "shape": features["observation.state"]["shape"]}}
for name in sys.argv[2].split(","):
    key = f"observation.images.{name.strip()}"
    if key not in features:
        sys.exit(f"error: IMAGES names `{name}`, but the dataset has no `{key}` "
                 f"(it has: {', '.join(k for k in features if k.startswith('observation.images.'))})")
    h, w, c = features[key]["shape"]
    inputs[key] = {"type": "VISUAL", "shape": [c, h, w]}
print(json.dumps(inputs))
PY
)"
POLICY_ARG=(--policy.type=diffusion)
if [[ -n "${INIT_FROM:-}" ]]; then
    [[ -f "$INIT_FROM/model.safetensors" && -f "$INIT_FROM/config.json" ]] || {
        echo "error: INIT_FROM=$INIT_FROM: expected a checkpoint's pretrained_model directory (model.safetensors, config.json)" >&2
        exit 2
    }
    POLICY_ARG=(--policy.path="$INIT_FROM")
fi
# ImageNet's statistics turn a mask's empty background into -2.1, and the convolutions' zero
# padding then makes the image's border the strongest feature: a from-scratch encoder trained
# that way gave the same features for every mask (docs/benchmarks.md, the fourth run).
case "$IMAGE_STATS" in
    dataset) USE_IMAGENET_STATS=false ;;
    imagenet) USE_IMAGENET_STATS=true ;;
    *) echo "error: IMAGE_STATS=$IMAGE_STATS: expected dataset or imagenet" >&2; exit 2 ;;
esac
[[ "$AMP" == true || "$AMP" == false ]] || { echo "error: AMP=$AMP: expected true or false" >&2; exit 2; }
RESIZE_ARGS=()
[[ "$RESIZE" == none ]] || RESIZE_ARGS=(--policy.resize_shape="$RESIZE")

case "$TRAINER" in
    memory) TRAIN=("$VENV/bin/python" "$REPO_ROOT/tools/lerobot/train_in_memory.py") ;;
    lerobot-train)
        TRAIN=("$VENV/bin/lerobot-train")
        [[ "$STATE_NOISE" =~ ^0*\.?0*$ ]] || { echo "error: STATE_NOISE=$STATE_NOISE needs TRAINER=memory (lerobot-train has no option for it)" >&2; exit 2; }
        ;;
    *) echo "error: TRAINER=$TRAINER: expected memory or lerobot-train" >&2; exit 2 ;;
esac

export HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 ACE_STATE_NOISE="$STATE_NOISE"
exec "${TRAIN[@]}" \
    --dataset.repo_id=ace/demos \
    --dataset.root="$DATASET" \
    --dataset.use_imagenet_stats="$USE_IMAGENET_STATS" \
    "${POLICY_ARG[@]}" \
    --policy.device="$DEVICE" \
    --policy.push_to_hub=false \
    --policy.input_features="$INPUTS" \
    --policy.pretrained_backbone_weights=null \
    --policy.use_group_norm=true \
    --policy.use_amp="$AMP" \
    --policy.down_dims="$DOWN_DIMS" \
    "${RESIZE_ARGS[@]}" \
    --policy.horizon="$HORIZON" \
    --policy.n_obs_steps="$N_OBS" \
    --policy.n_action_steps="$N_ACTION" \
    --policy.drop_n_last_frames=$(( HORIZON - N_ACTION - N_OBS + 1 )) \
    --policy.optimizer_lr="$LR" \
    --policy.scheduler_warmup_steps="$WARMUP" \
    --batch_size="$BATCH" \
    --steps="$STEPS" \
    --num_workers="$WORKERS" \
    --log_freq=25 \
    --save_freq="$SAVE_FREQ" \
    --seed="$SEED" \
    --output_dir="$OUT" \
    --wandb.enable=false
