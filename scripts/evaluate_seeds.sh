#!/usr/bin/env bash
# One checkpoint on one test set under several sampler seeds (the spread `python -m tools.seed_spread` prints).
# Usage: scripts/evaluate_seeds.sh CHECKPOINT DATA OUT_DIR SEED... [-- EVALUATE_ARGS...]
#   e.g. scripts/evaluate_seeds.sh assets/checkpoints/scissors.pt data/scissors-hard-test runs/seeds 0 1 2 3 -- --min-visib 0.3
# Writes OUT_DIR/NAME.sSEED.eval.json (NAME the checkpoint's stem); a seed whose JSON exists is skipped, so a rerun resumes.
set -euo pipefail
ckpt=$1 data=$2 out=$3
shift 3
seeds=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do seeds+=("$1"); shift; done
[ $# -gt 0 ] && shift
[ ${#seeds[@]} -gt 0 ] || { echo "evaluate_seeds: no seed given (usage: CHECKPOINT DATA OUT_DIR SEED... [-- ARGS])" >&2; exit 2; }
name=$(basename "$ckpt" .pt)
mkdir -p "$out"
for seed in "${seeds[@]}"; do
  json="$out/$name.s$seed.eval.json"
  [ -f "$json" ] && continue
  flow6d evaluate --checkpoint "$ckpt" --data "$data" --seed "$seed" --threads 1 --json "$json.part" "$@" \
      > "$out/$name.s$seed.log" 2>&1 || { tail -1 "$out/$name.s$seed.log" >&2; exit 1; }
  mv "$json.part" "$json"
done
python -m tools.seed_spread "$out/$name".s*.eval.json
