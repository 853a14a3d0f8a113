#!/usr/bin/env bash
# Tracked re-estimation speed of this checkout against an older commit, alternated ROUNDS times
# on the same machine (run it otherwise idle): `scripts/tracking_bench.py --objects 0 --batch 1 6
# 32 --repeats 7 --threads 2` in each (B objects' second views tracked in one call, against the
# same views cold-started in one call; test clouds from data/). The old commit runs this
# checkout's scripts/tracking_bench.py, so both sides measure the same way.
# Usage: [CATEGORIES=mug,can,box,bottle] scripts/tracking_ab.sh OLD_COMMIT [ROUNDS (default 2)]
# Output: runs/tracking-ab.txt
. "$(dirname "$0")/old_worktree.sh" "$@"
cp scripts/tracking_bench.py "$tree/scripts/tracking_bench.py"
out=runs/tracking-ab.txt
mkdir -p runs
echo "old $(git rev-parse --short "$old"), new $(git rev-parse --short HEAD)$(git diff --quiet || echo ' + uncommitted changes')" | tee "$out"
for r in $(seq "$rounds"); do
  for side in new old; do
    dir=$here
    [ "$side" = old ] && dir=$tree
    (cd "$dir" && PYTHONPATH="$dir" python scripts/tracking_bench.py --categories "${CATEGORIES:-mug,can,box,bottle}" \
        --objects 0 --batch 1 6 32 --repeats 7 --threads 2 --data "$here/data") 2>&1 \
        | grep "in one call" | sed "s/^/$side round $r: /" | tee -a "$out"
  done
done
