#!/usr/bin/env bash
# The occluded-copies and toppled-data ablation: continue a shipped checkpoint's hard-world
# fine-tune for STEPS steps on its mixed single and hard data (plus any EXTRA data folders, e.g.
# a toppled-heavy hard set), with COPIES of the samples added again cut by an occluding edge
# (TrainConfig.occluded_copies; 0 with no extra data is the control: the same steps on the same data).
# --init-new-bins: an extra folder may widen the translation bins (the same data gives the same bins).
# Usage: scripts/finetune_occluded.sh CATEGORY STEPS COPIES OUT_DIR [EXTRA_DATA_DIR...]
#   THREADS (default 1): torch threads; INIT (default assets/checkpoints/CATEGORY.pt): the checkpoint to continue;
#   LR (default the training config's 5e-4): the peak learning rate of the cosine schedule;
#   SUPPORT_MARGIN (default 0.006 m): table-point removal; 0 for the scissors, whose blades lie within 6 mm of the table;
#   STREAM=1: stream the batches (`flow6d train --stream`, bounded memory; the occluded copies become each sample
#   cut with probability COPIES / (1 + COPIES), the same mixture); STRAYS (with STREAM=1): the probability that a
#   sample also gets 2 % stray points (TrainConfig.stray_points). Writes OUT_DIR/CATEGORY.pt (resumable: rerun the same
#   command); then scripts/evaluate_hard.sh -d OUT_DIR -o OUT_DIR/eval CATEGORY
set -euo pipefail
category=$1
steps=$2
copies=$3
out=$4
shift 4
mkdir -p "$out"
flow6d train --category "$category" --model flow6d --data "data/$category-train" "data/$category-hard-train" "$@" \
    --out "$out/$category.pt" --init-from "${INIT:-assets/checkpoints/$category.pt}" --init-new-bins --max-steps "$steps" --minutes 600 \
    --seed 0 --no-progress --threads "${THREADS:-1}" --set "flow6d.encoder.support_margin=${SUPPORT_MARGIN:-0.006}" \
    --set flow6d.encoder.outlier_factor=4 --set "occluded_copies=$copies" ${LR:+--set "lr=$LR"} ${STREAM:+--stream --stream-workers 0} \
    ${STRAYS:+--set "stray_points=$STRAYS"}
