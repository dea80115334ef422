#!/usr/bin/env bash
# The paper's Fig. 3: stage-1 learning curves of MAPPER, MAPPER w/o traj, MAPPER w/o guid and PRIMAL*, an equal
# budget of agent-steps per run, 3 seeds each (docs/experiments/fig3/README.md).
#   bash docs/experiments/fig3/run.sh [OUTPUT_DIR] [BUDGET_AGENT_STEPS]
# MAPPER's arm is the recipe experiment's `shared-evo` (jobs/stage1.yaml, the same config and budget): with the
# same OUTPUT_DIR its completed runs are skipped, not run twice. Completed runs are skipped and interrupted ones
# resumed, so the script can be started again after a stop (or on another machine with the runs copied over).
# Then: python docs/experiments/recipe/analysis.py OUTPUT_DIR --figure fig3
set -uo pipefail
cd "$(dirname "$0")/../../.." || exit 2
OUT=${1:-/work/runs/recipe}
BUDGET=${2:-1500000}
source docs/experiments/common.sh
mkdir -p "$OUT"
# name | preset | the shipped policy its stage 2 makes (paper_policies.sh)
VARIANTS=(
  "shared-evo|jobs/stage1.yaml|mapper"
  "no-traj|jobs/ablation_no_traj.yaml|mapper-no-traj"
  "no-guid|jobs/ablation_no_guid.yaml|mapper-no-guid"
  "primal-star|jobs/primal_star.yaml|primal-star"
)
# Seed 0 of each arm is paper_policies.sh's stage 1 (same preset, seed and budget): once completed it is exported
# to policies/stage1/<policy>-s1 (about 0.5 MB; commit it), where that script's stage 2 starts from it.
keep() {  # run_dir policy
  [[ $(run_status "$1") == completed && ! -f policies/stage1/$2-s1/weights.pt ]] || return 0
  $BIN policy export "$1" --name "$2-s1" --to policies/stage1
}
SEEDS=${SEEDS:-"0 1 2"}
ONLY=${ONLY:-.}
for seed in $SEEDS; do
  for entry in "${VARIANTS[@]}"; do
    IFS='|' read -r name preset policy <<< "$entry"
    run="$name-s$seed"
    [[ $run =~ $ONLY ]] || continue
    budget_run "$OUT" "$run" "$preset" "$seed" "$BUDGET"
    [[ $seed == 0 ]] && keep "$OUT/$run" "$policy"
  done
done
