#!/usr/bin/env bash
# Hard-world training and held-out data (flow6d generate --scene hard; seeds: train 11, test 12).
# Usage: scripts/generate_hard_data.sh CATEGORY [TRAIN_NUM] [TEST_NUM] [WORKERS]
# A TRAIN_NUM of 0 makes the test set only. Resumable: rerun after an interruption.
set -euo pipefail
category=$1
train_num=${2:-4000}
test_num=${3:-400}
workers=${4:-1}
closed=0
case "$category" in drawer|dishwasher) closed=0.5 ;; esac
if [ "$train_num" -gt 0 ]; then
  flow6d generate --category "$category" --scene hard --split train --num "$train_num" --seed 11 \
      --out "data/$category-hard-train" --cache-dir data/objects --workers "$workers" --closed-fraction "$closed"
fi
flow6d generate --category "$category" --scene hard --split test --num "$test_num" --seed 12 \
    --out "data/$category-hard-test" --cache-dir data/objects --workers "$workers" --closed-fraction "$closed"
