#!/usr/bin/env bash
# Training and held-out data for the shipped checkpoints (seeds: train 1, test 2).
# Usage: scripts/generate_training_data.sh CATEGORY [TRAIN_NUM] [TEST_NUM] [WORKERS]
# Resumable: rerun after an interruption and finished shards are kept.
set -euo pipefail
category=$1
train_num=${2:-4000}
test_num=${3:-400}
workers=${4:-1}
# Open-task cabinets start closed in episodes; a closed cabinet's box hides which face is front
# (uniform states alone put 90-degree yaw errors into 8 of 10 drawer episodes), so half their
# samples have every joint in the lowest 10 % of its range.
closed=0
case "$category" in drawer|dishwasher) closed=0.5 ;; esac
flow6d generate --category "$category" --split train --num "$train_num" --seed 1 \
    --out "data/$category-train" --cache-dir data/objects --workers "$workers" --closed-fraction "$closed"
flow6d generate --category "$category" --split test --num "$test_num" --seed 2 \
    --out "data/$category-test" --cache-dir data/objects --workers "$workers" --closed-fraction "$closed"
