#!/usr/bin/env bash
# The passage curriculum (issue 24, docs/experiments/code_recipe/README.md): jobs/code_passages.yaml --init-from the
# shipped mapper-code, one run per seed, PASSAGES_S seconds of wall time each (both seeds at once: a core each
# on the 2-core machine), then the validation suite (jobs/eval/validation.yaml, seeds disjoint from Table I's
# and the generated suite's) for every seed's run beside mapper-code and LRA*, which chooses the policy shipped.
#   bash docs/experiments/code_recipe/passages.sh [RUNS_DIR] [STEP ...]
#       steps: train validate validate-crowd compact (default: train validate compact); validate-crowd: the crowd
#       validation suite (jobs/eval/validation_crowd.yaml), the same methods, into RUNS_DIR/validation-crowd
#   python docs/experiments/code_recipe/passages.py --redraw                 the figure and summary from the compact rows
#   PRESET=jobs/code_doors.yaml NAME=passages-doors bash docs/experiments/code_recipe/passages.sh ...
#                                      the second curriculum (runs passages-doors-s<seed>), the same steps
#   PASSAGES_STEPS=5600000 EXTRA="env.guidance.carrot_lookahead=1" PRESET=jobs/code_doors.yaml NAME=doors-la1 ...
#                                      the same at a budget of agent-steps, with more overrides (the runs that made
#                                      mapper-doors; then NAMES=doors-la1 BESIDE= ... validate compact)
#   PASSAGES_STEPS=3000000 INIT=mapper-doors PRESET=jobs/code_crowd.yaml NAME=crowd ...
#                                      the crowd stage from mapper-doors (and NAME=crowd-occ with
#                                      EXTRA="model.mask_occupied_moves=true": trained with the occupied-cell mask)
# An interrupted run resumes (--resume) when started again; a completed one is skipped.
set -uo pipefail
cd "$(dirname "$0")/../../.." || exit 2
OUT=${1:-/work/runs/passages}; shift || true
STEPS=${*:-"train validate compact"}
SEEDS=${SEEDS:-"0 1"}
PRESET=${PRESET:-jobs/code_passages.yaml}
NAME=${NAME:-passages}  # runs NAME-s<seed>; the validate step evaluates every NAMES run beside mapper-code
NAMES=${NAMES:-$NAME}
BESIDE=${BESIDE-"mapper-code lra_star"}  # the methods validated beside the runs (BESIDE= when their rows are packed)
PASSAGES_S=${PASSAGES_S:-3900}
PASSAGES_STEPS=${PASSAGES_STEPS:-}  # set: each run stops at these agent-steps instead (PASSAGES_S unused)
EXTRA=${EXTRA:-}                    # extra overrides of every run ("model.mask_occupied_moves=true")
INIT=${INIT:-mapper-code}           # the policy every run starts from (--init-from)
EPISODES=${EPISODES:-}  # empty: the validation suite's 20 episodes per setting
source docs/experiments/common.sh
mkdir -p "$OUT"

for step in $STEPS; do
  case $step in
    train)
      for seed in $SEEDS; do
        run=$NAME-s$seed
        state=$(run_status "$OUT/$run")
        if [[ $state == completed ]]; then echo "skip $run (completed)"; continue; fi
        mode=(--run-id "$run" --init-from "$INIT"); [[ -d $OUT/$run ]] && mode=(--resume "$run")
        echo "$(date -u +%FT%TZ) train $run ($state)"
        budget=(--set run.max_wall_time_s="$PASSAGES_S")
        [[ -n $PASSAGES_STEPS ]] && budget=(--set run.max_agent_steps="$PASSAGES_STEPS" --set run.max_wall_time_s=null)
        extra=(); for item in $EXTRA; do extra+=(--set "$item"); done
        $BIN train "$PRESET" --output "$OUT" "${mode[@]}" --quiet --set run.seed="$seed" \
          "${budget[@]}" "${extra[@]}" >> "$OUT/$run.log" 2>&1 &
      done
      wait ;;
    validate|validate-crowd)
      suite=jobs/eval/validation.yaml; eval_id=validation
      [[ $step == validate-crowd ]] && suite=jobs/eval/validation_crowd.yaml eval_id=validation-crowd
      methods=()
      for method in $BESIDE; do methods+=(--method "$method"); done
      for name in $NAMES; do
        for seed in $SEEDS; do methods+=(--method "$name-s$seed=$OUT/$name-s$seed"); done
      done
      resume=(); [[ -d $OUT/$eval_id ]] && resume=(--resume)
      episodes=(); [[ -n $EPISODES ]] && episodes=(--episodes "$EPISODES")
      $BIN eval --suite "$suite" "${methods[@]}" "${episodes[@]}" --workers 2 --output "$OUT" \
        --run-id "$eval_id" "${resume[@]}" ;;
    compact)
      crowd=(); [[ -d $OUT/validation-crowd ]] && crowd=(--validation-crowd "$OUT/validation-crowd")
      valid=(); [[ -d $OUT/validation ]] && valid=(--validation "$OUT/validation")
      $PY docs/experiments/code_recipe/passages.py "$OUT" "${valid[@]}" "${crowd[@]}" ;;
    *) echo "passages.sh: unknown step '$step' (expected train, validate, validate-crowd or compact)" >&2; exit 2 ;;
  esac
done
