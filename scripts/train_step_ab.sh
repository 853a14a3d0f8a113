#!/usr/bin/env bash
# Training-step speed of this checkout against an older commit, alternated ROUNDS times on the
# same machine (run it otherwise idle): `python -m tools.estimator_bench --threads 2 --steps 4`
# in each (Flow6D and regression steps at batch 128 on synthetic mug clouds; wall and CPU s).
# Usage: scripts/train_step_ab.sh OLD_COMMIT [ROUNDS (default 2)]   Output: runs/train-step-ab.txt
. "$(dirname "$0")/old_worktree.sh" "$@"
out=runs/train-step-ab.txt
mkdir -p runs
sides | tee "$out"
alternate "$out" "train step" python -m tools.estimator_bench --threads 2 --steps 4
