#!/usr/bin/env bash
# The paper's Fig. 3: stage-1 learning curves of MAPPER, MAPPER w/o traj, MAPPER w/o guid and PRIMAL*, an equal
# budget of agent-steps per run, 3 seeds each (docs/experiments/fig3.md once drawn).
#   bash jobs/experiments/fig3.sh [OUTPUT_DIR] [BUDGET_AGENT_STEPS]
# MAPPER's arm is the recipe experiment's `shared-evo` (jobs/stage1.yaml, the same config and budget): with the
# same OUTPUT_DIR its completed runs are skipped, not run twice. Completed runs are skipped and interrupted ones
# resumed, so the script can be started again after a stop (or on another machine with the runs copied over).
# Then: python analysis/experiments.py OUTPUT_DIR --figure fig3
set -uo pipefail
cd "$(dirname "$0")/../.."
OUT=${1:-/work/runs/recipe}
BUDGET=${2:-1500000}
source jobs/experiments/common.sh
mkdir -p "$OUT"
# name | preset
VARIANTS=(
  "shared-evo|jobs/stage1.yaml"
  "no-traj|jobs/ablation_no_traj.yaml"
  "no-guid|jobs/ablation_no_guid.yaml"
  "primal-star|jobs/primal_star.yaml"
)
SEEDS=${SEEDS:-"0 1 2"}
ONLY=${ONLY:-.}
for seed in $SEEDS; do
  for entry in "${VARIANTS[@]}"; do
    name=${entry%%|*}; preset=${entry#*|}
    run="$name-s$seed"
    [[ $run =~ $ONLY ]] || continue
    status=$(run_status "$OUT/$run")
    if [[ $status == completed ]]; then echo "skip $run (completed)"; continue; fi
    mode=(--run-id "$run"); [[ -d $OUT/$run ]] && mode=(--resume "$run")
    echo "$(date -u +%FT%TZ) start $run ($status)"
    $BIN train "$preset" --output "$OUT" "${mode[@]}" --quiet \
      --set run.seed=$seed --set run.max_agent_steps=$BUDGET --set run.max_wall_time_s=null \
      > "$OUT/$run.log" 2>&1
    echo "$(date -u +%FT%TZ) end $run rc=$?"
  done
done
