#!/usr/bin/env bash
# Estimator speed of this checkout against an older commit, alternated ROUNDS times on the same
# machine (run it otherwise idle): `python -m tools.estimator_bench --latency --throughput
# --threads 2 --hypotheses H` for H = 3 and 1, every shipped checkpoint, test clouds from data/
# where they exist. The old commit runs this checkout's tools/estimator_bench.py, so both sides
# measure the same way. Then `scripts/estimator_ab_table.py` prints the two sides' means.
# Usage: [CHECKPOINTS=mug,laptop] scripts/estimator_ab.sh OLD_COMMIT [ROUNDS (default 2)]   Output: runs/estimator-ab/
# (CHECKPOINTS: the bench's --checkpoints, stems or categories; default every shipped checkpoint)
. "$(dirname "$0")/old_worktree.sh" "$@"
cp tools/estimator_bench.py "$tree/tools/estimator_bench.py"
out=runs/estimator-ab
mkdir -p "$out"
sides > "$out/sides.txt"
for r in $(seq "$rounds"); do
  for H in 3 1; do
    for side in old new; do
      dir=$here
      [ "$side" = old ] && dir=$tree
      (cd "$dir" && PYTHONPATH="$dir" python -m tools.estimator_bench --latency --throughput --threads 2 --hypotheses "$H" \
          --repeats 10 --data "$here/data" ${CHECKPOINTS:+--checkpoints "$CHECKPOINTS"}) > "$out/$side-H$H-r$r.txt" 2>&1
    done
  done
done
python scripts/estimator_ab_table.py "$out" | tee "$out/table.txt"
