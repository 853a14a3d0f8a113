#!/usr/bin/env bash
# The pick/open benchmark with every view estimated from scratch (the default) and with tracking
# (`--tracking`), on the same seeded scenes, then the same with the object pushed mid-episode
# (`--disturb`). The two modes run side by side, one worker each; the benchmarks resume from their logs.
# Usage: scripts/tracking_episodes.sh OUT_DIR CATEGORIES DISTURB_CATEGORIES [EPISODES]
#   e.g. scripts/tracking_episodes.sh runs/tracking-episodes mug,box,bottle,can,bowl,laptop,drawer mug,box,laptop 50
# Writes OUT_DIR/{cold,tracked}.json and OUT_DIR/{cold,tracked}-disturb.json; then
#   python -m tools.tracking_episodes_table OUT_DIR
set -euo pipefail
out=$1 categories=$2 disturbed=$3 episodes=${4:-50}
mkdir -p "$out"
run() {  # MODE FLAGS...
  local mode=$1
  shift
  flow6d benchmark --categories "$categories" --episodes "$episodes" --seed 0 --estimator flow6d --workers 1 \
    --json "$out/$mode.json" "$@" > "$out/$mode.log" 2>&1
  flow6d benchmark --categories "$disturbed" --episodes "$episodes" --seed 0 --estimator flow6d --workers 1 \
    --disturb --json "$out/$mode-disturb.json" "$@" > "$out/$mode-disturb.log" 2>&1
}
run cold --no-tracking &
run tracked --tracking &
wait
