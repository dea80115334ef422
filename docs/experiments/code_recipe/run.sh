#!/usr/bin/env bash
# The measurement that decides how training learns the hard layouts (issue 24, docs/experiments/code_recipe/README.md):
# stage 1 at equal agent-step budgets, the authors' code's recipe (jobs/code_stage1.yaml) with and without the
# blocked-move mask, then success fitness and the explore step on the masked recipe. The paper's recipe is
# docs/experiments/recipe/recipe.parquet's shared-evo rows (jobs/stage1.yaml, the same budget and population).
#   bash docs/experiments/code_recipe/run.sh [OUTPUT_DIR] [BUDGET_AGENT_STEPS]
#   ONLY='^code-s' bash docs/experiments/code_recipe/run.sh ... & ONLY='^code-mask-s' bash ... &   # two queues
# Completed runs are skipped, interrupted ones resumed. Then:
#   python docs/experiments/recipe/analysis.py OUTPUT_DIR --figure code_recipe   (rows into recipe/recipe.parquet,
#   the figure and table into this folder)
set -uo pipefail
cd "$(dirname "$0")/../../.." || exit 2
OUT=${1:-/work/runs/code}
BUDGET=${2:-1500000}
source docs/experiments/common.sh
mkdir -p "$OUT"
MASK="--set model.mask_blocked_moves=true"
# name | seeds | overrides of jobs/code_stage1.yaml
VARIANTS=(
  "code|0 1 2|"
  "code-mask|0 1 2|$MASK"
  "code-mask-success|0 1|$MASK --set evolution.fitness=success_return"
  "code-mask-explore|0 1|$MASK --set evolution.explore.enabled=true"
  # fewer networks than agents (stage 2 runs 4 members for 20 agents, not the code's 20): 2 members, each
  # driving 2 of a world's 4 agents, against code-mask's 4 (one network per agent)
  "code-mask-m2|0 1|$MASK --set population.size=2"
)
ONLY=${ONLY:-.}  # a regular expression on the run name: run only those
EXTRA=${EXTRA:-}  # overrides added to every run started here
for entry in "${VARIANTS[@]}"; do
  name=${entry%%|*}; rest=${entry#*|}; seeds=${rest%%|*}; overrides=${rest#*|}
  for seed in $seeds; do
    run="$name-s$seed"
    [[ $run =~ $ONLY ]] || continue
    # shellcheck disable=SC2086  # the overrides are words
    budget_run "$OUT" "$run" jobs/code_stage1.yaml "$seed" "$BUDGET" $overrides $EXTRA
  done
done
