#!/usr/bin/env bash
# One category's hard-world fine-tune from scratch to candidate: its single-object and hard-world
# data (scripts/generate_training_data.sh, scripts/generate_hard_data.sh: 4000 single + 3000 hard
# training samples, 400 hard test samples), then scripts/finetune_hard.sh for MINUTES of wall time.
# Usage: scripts/retrain_hard.sh CATEGORY MODEL MINUTES [WORKERS]
#   MODEL: flow6d or regression. Writes runs/hard-ft/NAME.pt; every step resumes when rerun.
# Run on an otherwise idle machine: the step time (and so what MINUTES buys) depends on the load.
set -euo pipefail
category=$1
model=$2
minutes=$3
workers=${4:-2}
here=$(dirname "$0")
"$here/generate_training_data.sh" "$category" 4000 400 "$workers"
"$here/generate_hard_data.sh" "$category" 3000 400 "$workers"
"$here/finetune_hard.sh" "$category" "$model" "$minutes" --threads "$workers"
