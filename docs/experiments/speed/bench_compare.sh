#!/usr/bin/env bash
# `mapper-pbt bench train` of two checkouts, alternated in one run on one machine (shared machines are noisy:
# the ratio carries over, not the absolute figures).
#   bash docs/experiments/speed/bench_compare.sh BASE_REV [ROUNDS] [SECONDS] [-- bench train args...]
# The base revision is checked out in a temporary git worktree and run with this checkout's virtualenv
# (PYTHONPATH first), so both use the same packages. One JSON line per run: {"rev", "round", ...bench fields}.
# HEAD_ARGS: extra bench arguments for this checkout only (e.g. HEAD_ARGS="--set a2c.bf16=true" to measure a
# path the base does not take by default against the base's default).
set -euo pipefail
cd "$(dirname "$0")/../../.."
BASE=${1:?base revision}; ROUNDS=${2:-3}; SECONDS_EACH=${3:-20}; shift $(( $# < 3 ? $# : 3 ))
[[ ${1:-} == -- ]] && shift
PY=$(pwd)/.venv/bin/python
BASEDIR=$(mktemp -d /tmp/mapper-bench-base.XXXXXX)
trap 'git worktree remove --force "$BASEDIR" >/dev/null 2>&1 || true' EXIT
git worktree add --detach "$BASEDIR" "$BASE" >/dev/null 2>&1
export OMP_NUM_THREADS=1
HEAD_ARGS=${HEAD_ARGS:-}
run() {  # dir label round [bench args...]
  (cd "$1" && PYTHONPATH="$1" "$PY" -m mapper_pbt.cli bench train --seconds "$SECONDS_EACH" --json "${@:4}" | tail -1 |
    "$PY" -c "import json, sys; d = json.loads(sys.stdin.read()); print(json.dumps({'rev': '$2', 'round': $3, **d}))")
}
run "$BASEDIR" base 0 "$@" > /dev/null   # warm the base's numba cache
for round in $(seq 1 "$ROUNDS"); do
  run "$BASEDIR" "base:$BASE" "$round" "$@"
  # shellcheck disable=SC2086
  run "$(pwd)" "head:$(git rev-parse --short HEAD)+wt${HEAD_ARGS:+ $HEAD_ARGS}" "$round" "$@" $HEAD_ARGS
done
