#!/usr/bin/env bash
# Re-evaluate shipped checkpoints on their held-out data (what scripts/train_shipped.sh does after training).
# Usage: scripts/evaluate_shipped.sh [-H HYPOTHESES] [-t TEST] [NAME ...]
#   -H: pooled hypotheses per cloud (default: the checkpoint's, 3); writes runs/NAME.hH[.TEST].eval.json
#   -t: test-set suffix, data/CATEGORY-TEST (default: test, the 400-sample set of
#       scripts/generate_training_data.sh; test2k: 2000 samples, seed 3, see the README); writes runs/NAME[.hH].TEST.eval.json
#   NAME: checkpoint stems, e.g. box box-regression (default: every shipped checkpoint)
# Without -H and -t it rewrites runs/NAME.eval.json, the file the README tables come from.
set -euo pipefail
hyp=""
test="test"
while getopts "H:t:" opt; do
  case $opt in
    H) hyp=$OPTARG ;;
    t) test=$OPTARG ;;
    *) exit 2 ;;
  esac
done
shift $((OPTIND - 1))
names=("$@")
if [ ${#names[@]} -eq 0 ]; then
  for ckpt in assets/checkpoints/*.pt; do names+=("$(basename "$ckpt" .pt)"); done
fi
tag=""
extra=()
if [ -n "$hyp" ]; then tag=".h$hyp"; extra=(--hypotheses "$hyp"); fi
[ "$test" != "test" ] && tag="$tag.$test"
mkdir -p runs
for name in "${names[@]}"; do
  category=${name%-regression}
  flow6d evaluate --checkpoint "assets/checkpoints/$name.pt" --data "data/$category-$test" \
      --json "runs/$name$tag.eval.json" "${extra[@]}" --threads 1 | tr "\r" "\n" | grep -v "it/s" || true
done
