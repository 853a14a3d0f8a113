#!/usr/bin/env bash
# Tracked re-estimation speed of the two tracking modes (`TrackingConfig.mode`: anchor, the
# default, and late), alternated ROUNDS times on the same machine (run it otherwise idle):
# `scripts/tracking_bench.py --objects 0 --batch 1 6 32 --repeats 7 --threads 2 --mode M` (B
# objects' second views tracked in one call, against the same views cold-started in one call;
# test clouds from data/).
# Usage: [CATEGORIES=mug,can,box,bottle] scripts/tracking_modes.sh [ROUNDS (default 2)]
# Output: runs/tracking-modes.txt
set -euo pipefail
rounds=${1:-2}
out=runs/tracking-modes.txt
mkdir -p runs
echo "tracking modes at $(git rev-parse --short HEAD)$(git diff --quiet || echo ' + uncommitted changes')" | tee "$out"
for r in $(seq "$rounds"); do
  for mode in anchor late; do
    PYTHONPATH=. python scripts/tracking_bench.py --categories "${CATEGORIES:-mug,can,box,bottle}" --objects 0 \
      --batch 1 6 32 --repeats 7 --threads 2 --mode "$mode" 2>&1 | grep "in one call" | sed "s/^/$mode round $r: /" | tee -a "$out"
  done
done
# The mean over rounds of each mode's tracked and cold ms per object, per category and batch size.
echo "means over $rounds rounds, ms per object: tracked (late, anchor), cold" | tee -a "$out"
awk '/in one call/ {mode=$1; key=$4 " " $5; tr[mode, key] += $13; co[key] += $NF; n[mode, key]++; m[key]++; keys[key]=1}
     END {for (k in keys) printf "%-14s tracked late %5.2f, anchor %5.2f   cold %5.2f\n", k,
          tr["late", k] / n["late", k], tr["anchor", k] / n["anchor", k], co[k] / m[k]}' \
    "$out" | sort -V | tee -a "$out.means"
cat "$out.means" >> "$out" && rm "$out.means"
