#!/usr/bin/env bash
# Fine-tune a shipped checkpoint on mixed single and hard-world data (the hard world's wider
# translations give new bins: --init-new-bins), with table-point removal on (encoder.support_margin).
# Usage: scripts/finetune_hard.sh CATEGORY MODEL MINUTES [extra flow6d train flags...]
#   MODEL: flow6d or regression; source: assets/checkpoints/CATEGORY[-regression].pt
# Writes runs/hard-ft/NAME.pt (resumable: rerun the same command). Needs data/CATEGORY-train
# (scripts/generate_training_data.sh) and data/CATEGORY-hard-train (scripts/generate_hard_data.sh).
set -euo pipefail
category=$1
model=$2
minutes=$3
shift 3
name=$category
[ "$model" = "regression" ] && name=$category-regression
mkdir -p runs/hard-ft
src="runs/hard-ft/$name.source.pt"
[ -f "$src" ] || cp "assets/checkpoints/$name.pt" "$src"
flow6d train --category "$category" --model "$model" --data "data/$category-train" "data/$category-hard-train" \
    --out "runs/hard-ft/$name.pt" --init-from "$src" --init-new-bins --minutes "$minutes" --seed 0 --no-progress \
    --set "$model.encoder.support_margin=0.006" "$@"
