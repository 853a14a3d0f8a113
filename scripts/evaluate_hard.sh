#!/usr/bin/env bash
# Hard-world evaluation of checkpoints: the hard test split (objects with visib_fract >= 0.3), the
# single-object test set as it is (the no-regression check) and under the two cloud perturbations;
# Flow6D, its stage 1, and the regression baseline where one exists. Needs data/C-hard-test (scripts/generate_hard_data.sh) and data/C-test
# (scripts/generate_training_data.sh).
# Usage: scripts/evaluate_hard.sh [-d CKPT_DIR] [-o OUT_DIR] CATEGORY ...
#   -d: where the checkpoints are (default assets/checkpoints); -o: where the JSONs go (default runs/hard)
# Writes OUT_DIR/NAME.{hard,single,edge,stray}.eval.json and OUT_DIR/C-stage1.hard.eval.json;
# `python -m tools.pose_report --hard OUT_DIR` prints the tables.
set -euo pipefail
ckpts=assets/checkpoints
out=runs/hard
while getopts "d:o:" opt; do
  case $opt in
    d) ckpts=$OPTARG ;;
    o) out=$OPTARG ;;
    *) exit 2 ;;
  esac
done
shift $((OPTIND - 1))
mkdir -p "$out"
quiet() { tr "\r" "\n" | grep -v "it/s" || true; }
for category in "$@"; do
  names=("$category")
  [ -f "$ckpts/$category-regression.pt" ] && names+=("$category-regression")
  for name in "${names[@]}"; do
    ckpt="$ckpts/$name.pt"
    flow6d evaluate --checkpoint "$ckpt" --data "data/$category-hard-test" --min-visib 0.3 \
        --json "$out/$name.hard.eval.json" --threads 1 | quiet
    flow6d evaluate --checkpoint "$ckpt" --data "data/$category-test" --json "$out/$name.single.eval.json" \
        --threads 1 | quiet
    for kind in occluding-edge stray-points; do
      case $kind in occluding-edge) tag=edge ;; *) tag=stray ;; esac
      flow6d evaluate --checkpoint "$ckpt" --data "data/$category-test" --perturb "$kind" \
          --json "$out/$name.$tag.eval.json" --threads 1 | quiet
    done
  done
  flow6d evaluate --checkpoint "$ckpts/$category.pt" --data "data/$category-hard-test" --min-visib 0.3 \
      --estimator stage1 --json "$out/$category-stage1.hard.eval.json" --threads 1 | quiet
done
