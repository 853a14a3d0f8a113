#!/usr/bin/env bash
# The shipped checkpoints with fewer sampler steps (`flow6d evaluate --sampler-steps DFM,CFM`), each
# category's single-object and hard test sets (scripts/generate_training_data.sh, generate_hard_data.sh;
# the hard sets scored at visib_fract >= 0.3), sampler seeds 0-3.
# Usage: scripts/sampler_steps_sweep.sh OUT_DIR "CATEGORY..." DFM,CFM...
#   e.g. scripts/sampler_steps_sweep.sh runs/steps "mug laptop" 10,10 3,2
# Writes OUT_DIR/DFM_CFM/{single,hard}/CATEGORY.sSEED.eval.json; finished reports are kept, so a rerun resumes.
# Then: python -m tools.seed_spread --across OUT_DIR/3_2/hard/*.eval.json (and per category without --across).
set -euo pipefail
out=$1 categories=$2
shift 2
for steps in "$@"; do
  dir="$out/${steps/,/_}"
  for c in $categories; do
    scripts/evaluate_seeds.sh "assets/checkpoints/$c.pt" "data/$c-test" "$dir/single" 0 1 2 3 -- --sampler-steps "$steps" > /dev/null
    scripts/evaluate_seeds.sh "assets/checkpoints/$c.pt" "data/$c-hard-test" "$dir/hard" 0 1 2 3 -- --sampler-steps "$steps" --min-visib 0.3 > /dev/null
  done
done
