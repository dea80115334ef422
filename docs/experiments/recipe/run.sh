#!/usr/bin/env bash
# The measurement that decides the population scheme and the recipe (docs/experiments/recipe/README.md):
# stage 1 (jobs/stage1.yaml), population 4, an equal budget of agent-steps per run, several seeds.
#   bash docs/experiments/recipe/run.sh [OUTPUT_DIR] [BUDGET_AGENT_STEPS]
# Runs that completed are skipped, runs that were interrupted are resumed (--resume), so the script can be
# started again after a stop, on this machine or on another one with the run directories copied over.
# Then: python docs/experiments/recipe/analysis.py OUTPUT_DIR   (compact Parquet + figures in this folder)
# Two queues may run side by side on disjoint run names (ONLY=...), never two on the same run.
set -uo pipefail
cd "$(dirname "$0")/../../.." || exit 2
OUT=${1:-/work/runs/recipe}
BUDGET=${2:-1500000}
source docs/experiments/common.sh
mkdir -p "$OUT"
# name | overrides  (the order is the order they run in: first seeds of every scheme, then more seeds)
VARIANTS=(
  "shared-evo|--set population.interaction=shared"
  "self-evo|--set population.interaction=self"
  "shared-noevo|--set population.interaction=shared --set evolution.enabled=false"
  "self-noevo|--set population.interaction=self --set evolution.enabled=false"
  "shared-paper|--set population.interaction=shared --set a2c.recipe=paper"
  # bf16 autocast against shared-evo's fp32 (issue 7's precision comparison; needs native bf16: AMX or
  # AVX512-BF16, else the learner falls back to fp32 and the run says so)
  "shared-evo-bf16|--set population.interaction=shared --set a2c.bf16=true"
  # the paper's Algorithm 1 as written (= jobs/algorithm1.yaml, tests/system/test_jobs.py): Monte-Carlo returns, one update
  # per episode, selection by the discounted R_i; one network per agent as in every arm here (issue 25)
  "algorithm1|--set population.interaction=shared --set a2c.returns=monte_carlo --set evolution.fitness=discounted_return"
  # ... and with the paper's plain loss as well (a2c.recipe=paper: reward scale 1, raw advantages, no clipping):
  # Algorithm 1 loss included, the run that says whether the "plain A2C collapses" result holds without n-step
  "algorithm1-paper|--set population.interaction=shared --set a2c.returns=monte_carlo --set evolution.fitness=discounted_return --set a2c.recipe=paper"
)
SEEDS=${SEEDS:-"0 1 2"}
ONLY=${ONLY:-.}  # a regular expression on the run name: run only those (e.g. ONLY='^self-' for one arm)
EXTRA=${EXTRA:-}  # overrides added to every run started here (e.g. EXTRA="--set a2c.bf16=false": fp32)
for seed in $SEEDS; do
  for entry in "${VARIANTS[@]}"; do
    name=${entry%%|*}; overrides=${entry#*|}
    # 2 seeds suffice for the evolution-off and paper-recipe arms (the issue's minimum); 3 for the others
    # (ONLY='^algorithm1-' SEEDS="0 1 2" EXTRA="--set a2c.bf16=false": Algorithm 1's three seeds alone, in fp32)
    if [[ $seed == 2 && $name != *-evo && $name != *-bf16 && $name != algorithm1* ]]; then continue; fi
    run="$name-s$seed"
    [[ $run =~ $ONLY ]] || continue
    # shellcheck disable=SC2086  # the overrides are words
    budget_run "$OUT" "$run" jobs/stage1.yaml "$seed" "$BUDGET" $overrides $EXTRA
  done
done
