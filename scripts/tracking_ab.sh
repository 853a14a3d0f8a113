#!/usr/bin/env bash
# Tracked re-estimation speed of this checkout against an older commit, alternated ROUNDS times
# on the same machine (run it otherwise idle): `scripts/tracking_bench.py --objects 0 --batch 1 6
# 32 --repeats 7 --threads 2` in each (B objects' second views tracked in one call, against the
# same views cold-started in one call; test clouds from data/). The old commit runs this
# checkout's scripts/tracking_bench.py, so both sides measure the same way (where it can: below).
# Each side tracks in its default mode; `scripts/tracking_modes.sh` compares the modes of this checkout.
# Usage: [CATEGORIES=mug,can,box,bottle] scripts/tracking_ab.sh OLD_COMMIT [ROUNDS (default 2)]
# Output: runs/tracking-ab.txt
. "$(dirname "$0")/old_worktree.sh" "$@"
# An old commit from before `tracking.refine` (and the anchor mode) runs its own bench, which
# prints the same lines, in the one mode it had (late).
if grep -q "^def refine" "$tree/perception/tracking.py"; then
  cp scripts/tracking_bench.py "$tree/scripts/tracking_bench.py"
fi
out=runs/tracking-ab.txt
mkdir -p runs
sides | tee "$out"
alternate "$out" "in one call" python scripts/tracking_bench.py --categories "${CATEGORIES:-mug,can,box,bottle}" \
    --objects 0 --batch 1 6 32 --repeats 7 --threads 2 --data "$here/data"
# The mean over rounds of each side's tracked and cold ms per object, per category and batch size.
echo "means over $rounds rounds, ms per object: tracked (old -> new), cold (old -> new)" | tee -a "$out"
awk '/in one call/ {side=$1; key=$4 " " $5; tr[side, key] += $13; co[side, key] += $NF; n[side, key]++; keys[key]=1}
     END {for (k in keys) printf "%-14s tracked %5.2f -> %5.2f   cold %5.2f -> %5.2f\n", k,
          tr["old", k] / n["old", k], tr["new", k] / n["new", k], co["old", k] / n["old", k], co["new", k] / n["new", k]}' \
    "$out" | sort -V | tee -a "$out.means"
cat "$out.means" >> "$out" && rm "$out.means"
