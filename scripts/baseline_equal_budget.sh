#!/usr/bin/env bash
# Flow6D against the regression baseline at equal training budgets (the hard-world issue): each
# rigid category's single-world baseline (kept in git at 616fe2b) fine-tuned on the data the
# shipped Flow6D checkpoint was fine-tuned on (4000 single-object + 3000 hard-world samples), in
# the same rounds of batch-128 steps (docs/hard-world.md, "The shipped rigid checkpoints": each
# round a cosine schedule of its own from the previous round's weights),
# with the same preprocessing (table-point removal at 6 mm, isolated-point rejection at factor 4).
# Equal steps are equal samples seen; a baseline step costs about a third to a half of a Flow6D
# step, so the baseline gets less compute than Flow6D did. Then both are evaluated side by side.
# Usage: scripts/baseline_equal_budget.sh [CATEGORY ...]   (default: bottle bowl box can mug)
#   THREADS (default 1): torch threads per run; OUT (default runs/equal-budget).
# Writes OUT/C-regression.pt (the last round), OUT/C.pt (a copy of the shipped Flow6D) and
# OUT/eval (scripts/evaluate_hard.sh); `python -m tools.pose_report --hard OUT/eval` prints the
# tables. Data generation and every training round resume when rerun; the evaluations run again.
set -euo pipefail
here=$(dirname "$0")
out=${OUT:-runs/equal-budget}
categories=("$@")
[ ${#categories[@]} -gt 0 ] || categories=(bottle bowl box can mug)
rounds_of() {  # the shipped Flow6D checkpoint's hard-world rounds, in steps
  case $1 in
    bottle) echo "707 1000" ;;
    bowl) echo "731" ;;
    box) echo "899 400 1000 1000" ;;
    can) echo "412 1000" ;;
    mug) echo "1014 400 1000 1000" ;;
    *) echo "baseline_equal_budget.sh: $1 is not a rigid category (bottle, bowl, box, can, mug)" >&2; return 2 ;;
  esac
}
for category in "${categories[@]}"; do rounds_of "$category" > /dev/null; done  # every name checked before hours of work
mkdir -p "$out"
for category in "${categories[@]}"; do
  rounds=$(rounds_of "$category")
  "$here/generate_training_data.sh" "$category" 4000 400 1
  "$here/generate_hard_data.sh" "$category" 3000 400 1
  src="$out/$category-regression.source.pt"
  [ -f "$src" ] || git show "616fe2b:assets/checkpoints/$category-regression.pt" > "$src"
  init=$src
  i=0
  for steps in $rounds; do
    i=$((i + 1))
    ckpt="$out/rounds/$category-regression-$i.pt"
    mkdir -p "$out/rounds"
    flow6d train --category "$category" --model regression --data "data/$category-train" "data/$category-hard-train" \
        --out "$ckpt" --init-from "$init" --max-steps "$steps" --minutes 600 --seed 0 --no-progress \
        --threads "${THREADS:-1}" --set regression.encoder.support_margin=0.006 \
        --set regression.encoder.outlier_factor=4 --set occluded_copies=0
    init=$ckpt
  done
  cp "$init" "$out/$category-regression.pt"
  cp "assets/checkpoints/$category.pt" "$out/$category.pt"
  "$here/evaluate_hard.sh" -d "$out" -o "$out/eval" "$category"
done
