#!/usr/bin/env bash
# Fine-tune a Flow6D checkpoint on its category's training data, then ship and evaluate it
# (what scripts/train_shipped.sh does for a fresh run).
# Usage: scripts/finetune_shipped.sh CATEGORY MINUTES SOURCE_CKPT [extra flow6d train flags...]
#   SOURCE_CKPT: the weights to start from, e.g. the checkpoint shipped at an earlier commit:
#       git show f78ff46:assets/checkpoints/can.pt > runs/v2/can.pt
#   The model config is the source's; --set changes what differs (e.g. flow6d.dfm.mse_form=expected).
# Writes runs/ft/CATEGORY.pt (resumable: rerun the same command), copies it to assets/checkpoints/.
set -euo pipefail
category=$1
minutes=$2
source_ckpt=$3
shift 3
out="runs/ft/$category.pt"
mkdir -p runs/ft
flow6d train --category "$category" --data "data/$category-train" --out "$out" --init-from "$source_ckpt" \
    --minutes "$minutes" --seed 0 --no-progress "$@"
cp "$out" "assets/checkpoints/$category.pt"
flow6d evaluate --checkpoint "assets/checkpoints/$category.pt" --data "data/$category-test" --json "runs/$category.eval.json"
