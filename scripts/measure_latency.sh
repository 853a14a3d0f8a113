#!/usr/bin/env bash
# Batch-1 latency of every shipped checkpoint on its own test data, for the README tables:
# `flow6d evaluate` on the first 50 test samples (medians over those 50 clouds, batch 1), 2 threads.
# Run it on an otherwise idle machine. Output: runs/latency/NAME.eval.json (tools.pose_report --latency runs/latency).
# Usage: scripts/measure_latency.sh [-H HYPOTHESES] [NAME ...]   (checkpoint names, e.g. box can-regression; default: all)
#   -H: pooled hypotheses per cloud (default: the checkpoint's); output then in runs/latency-hH/
set -euo pipefail
out=runs/latency
extra=()
while getopts "H:" opt; do
  case $opt in
    H) out=runs/latency-h$OPTARG; extra=(--hypotheses "$OPTARG") ;;
    *) exit 2 ;;
  esac
done
shift $((OPTIND - 1))
mkdir -p "$out"
names=("$@")
if [ ${#names[@]} -eq 0 ]; then
  for ckpt in assets/checkpoints/*.pt; do names+=("$(basename "$ckpt" .pt)"); done
fi
for name in "${names[@]}"; do
  ckpt="assets/checkpoints/$name.pt"
  category=${name%-regression}
  flow6d evaluate --checkpoint "$ckpt" --data "data/$category-test" --max-samples 50 --threads 2 \
      --json "$out/$name.eval.json" "${extra[@]}" > /dev/null
  python -c "import json,sys; d=json.load(open(sys.argv[1])); print(sys.argv[2], d['latency_ms'])" "$out/$name.eval.json" "$name"
done
