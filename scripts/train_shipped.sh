#!/usr/bin/env bash
# The commands that train the shipped checkpoints (assets/checkpoints/), with their data.
# Usage: scripts/train_shipped.sh CATEGORY MODEL MINUTES [extra flow6d train flags...]
#   MODEL: flow6d -> assets/checkpoints/CATEGORY.pt, regression -> CATEGORY-regression.pt
# Data: scripts/generate_training_data.sh CATEGORY (train seed 1, test seed 2).
# Resumable: rerun the same command after an interruption.
set -euo pipefail
category=$1
model=$2
minutes=$3
shift 3
suffix=""
[ "$model" = "regression" ] && suffix="-regression"
out="assets/checkpoints/$category$suffix.pt"
mkdir -p runs
flow6d train --category "$category" --data "data/$category-train" --out "runs/$category$suffix.pt" \
    --model "$model" --minutes "$minutes" --seed 0 --no-progress "$@"
cp "runs/$category$suffix.pt" "$out"
flow6d evaluate --checkpoint "$out" --data "data/$category-test" --json "runs/$category$suffix.eval.json"
