# Sourced by the A/B scripts (`. scripts/old_worktree.sh OLD_COMMIT [ROUNDS]`): checks OLD_COMMIT
# out in a temporary worktree, removed on exit, and sets $old, $rounds (default 2), $here (this
# checkout) and $tree (the old one), and defines `alternate` and `sides` (below).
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

# sides: the line naming the two commits compared ("old C1, new C2", and whether this checkout
# has uncommitted changes), which each A/B output starts with.
sides() {
  echo "old $(git rev-parse --short "$old"), new $(git rev-parse --short HEAD)$(git diff --quiet || echo ' + uncommitted changes')"
}
