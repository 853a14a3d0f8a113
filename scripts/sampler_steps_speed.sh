#!/usr/bin/env bash
# Estimator speed at several sampler-step pairs, alternated ROUNDS times on the same machine (run it
# otherwise idle): `python -m tools.estimator_bench --latency --throughput --threads 2 --hypotheses H
# --sampler-steps DFM,CFM` on the given checkpoints, test clouds from data/ where they exist.
# Then `scripts/sampler_steps_speed_table.py` prints each pair's means.
# Usage: scripts/sampler_steps_speed.sh OUT_DIR ROUNDS H CHECKPOINTS DFM,CFM...
#   e.g. scripts/sampler_steps_speed.sh runs/steps-speed 2 3 mug,can,laptop,scissors 10,10 5,5 3,2
set -euo pipefail
out=$1 rounds=$2 H=$3 checkpoints=$4
shift 4
mkdir -p "$out"
for r in $(seq "$rounds"); do
  for pair in "$@"; do
    python -m tools.estimator_bench --latency --throughput --threads 2 --hypotheses "$H" --repeats 10 \
        --checkpoints "$checkpoints" --sampler-steps "$pair" --data "$PWD/data" > "$out/${pair/,/_}-H$H-r$r.txt" 2>&1
  done
done
python scripts/sampler_steps_speed_table.py "$out" "$H" | tee "$out/table-H$H.txt"
