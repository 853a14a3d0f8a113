# Sourced by the A/B scripts (`. scripts/old_worktree.sh OLD_COMMIT [ROUNDS]`): checks OLD_COMMIT
# out in a temporary worktree, removed on exit, and sets $old, $rounds (default 2), $here (this
# checkout) and $tree (the old one).
set -euo pipefail
old=$1
rounds=${2:-2}
here=$(pwd)
tree=$(mktemp -d)
trap 'git worktree remove --force "$tree"' EXIT
git worktree add -q --detach "$tree" "$old"
