# Sourced by the A/B scripts (`. scripts/old_worktree.sh OLD_COMMIT [ROUNDS]`): checks OLD_COMMIT
# out in a temporary worktree, removed on exit, and sets $old, $rounds (default 2), $here (this
# checkout) and $tree (the old one), and defines `alternate` (below).
set -euo pipefail
old=$1
rounds=${2:-2}
here=$(pwd)
tree=$(mktemp -d)
trap 'git worktree remove --force "$tree"' EXIT
git worktree add -q --detach "$tree" "$old"

# alternate OUT PATTERN COMMAND...: $rounds rounds of COMMAND, each in this checkout ("new") and
# then in the old one (from its root, on its PYTHONPATH); the output lines matching PATTERN are
# appended to OUT, each prefixed with "SIDE round R: ".
alternate() {
  local out=$1 pattern=$2 r side dir
  shift 2
  for r in $(seq "$rounds"); do
    for side in new old; do
      dir=$here
      [ "$side" = old ] && dir=$tree
      (cd "$dir" && PYTHONPATH="$dir" "$@") 2>&1 | grep "$pattern" | sed "s/^/$side round $r: /" | tee -a "$out"
    done
  done
}
