#!/usr/bin/env bash
# The shipped policies (policies/<name>/) and the paper's tables, as they were made: stage 1, stage 2 from it
# (--init-from), export, then Table I and Fig. 4 on the same seeded episodes (docs/results.md).
#   bash docs/experiments/paper_policies/run.sh [RUNS_DIR] [STEP ...]
# Steps: mapper, no-traj, no-guid, primal-star (train + export), table1, goal-range (evaluate what is
# exported), pack (compact eval rows into docs/results/ and redraw docs/results.md). Without steps: all.
# more-mapper, more-no-traj, more-no-guid, more-primal-star, more-code (mapper-code): another sitting of that policy's stage 2, MORE_S
# seconds --init-from the shipped policy (its run directory may be gone), exported over it; the policy's
# manifest keeps every sitting's budget (`mapper-pbt policy list` sums them). MORE_STEPS (agent-steps) instead
# of MORE_S bounds the sitting by agent-steps, not wall time: an equal budget on another machine (an ablation
# brought to `mapper`'s stage-2 agent-steps, docs/experiments/stage2/README.md).
# Every training step resumes an interrupted run (--resume) and skips a completed one, and every evaluation
# resumes its run (eval --resume), so the script can be started again after a stop, here or on another
# machine with RUNS_DIR copied over; a stage 1 exported to policies/stage1/ (and committed) is not trained
# again where RUNS_DIR lacks it.
# Budgets: STAGE1_STEPS agent-steps for stage 1 (the Fig. 3 / recipe budget), STAGE2_S seconds of stage 2.
# METHODS: what table1 and goal-range evaluate (default: LRA* and the paper's four learned policies).
# TRAIN_SETS: extra overrides for every training step ("population.size=8 a2c.lr=1e-4": a bigger machine, a
# smoke test). MAPPER_PBT_POLICIES: the policies directory read and written (default: the checkout's policies/).
set -uo pipefail
cd "$(dirname "$0")/../../.." || exit 2
OUT=${1:-/work/runs/paper}; shift || true
STEPS=${*:-"mapper no-traj no-guid primal-star table1 goal-range pack"}
STAGE1_STEPS=${STAGE1_STEPS:-1500000}
STAGE2_S=${STAGE2_S:-7200}
MORE_S=${MORE_S:-2400}
MORE_STEPS=${MORE_STEPS:-}      # set: the more-<policy> sitting stops at these agent-steps (MORE_S unused)
EPISODES=${EPISODES:-}          # empty: the suites' 100 episodes per setting
METHODS=${METHODS:-"lra_star mapper mapper-no-traj mapper-no-guid primal-star"}
source docs/experiments/common.sh
mkdir -p "$OUT"
POLICIES=${MAPPER_PBT_POLICIES:-policies}
train_sets=(); for item in ${TRAIN_SETS:-}; do train_sets+=(--set "$item"); done

train() {  # run_id preset [overrides...]
  local run=$1 preset=$2; shift 2
  local state; state=$(run_status "$OUT/$run")
  if [[ $state == completed ]]; then echo "skip $run (completed)"; return 0; fi
  local mode=(--run-id "$run"); [[ -d $OUT/$run ]] && mode=(--resume "$run")
  echo "$(date -u +%FT%TZ) train $run ($state)"
  $BIN train "$preset" --output "$OUT" "${mode[@]}" --quiet "$@" "${train_sets[@]}" >> "$OUT/$run.log" 2>&1
  local rc=$?  # before the echo: its $(date) would reset $?
  echo "$(date -u +%FT%TZ) end $run rc=$rc"
}

two_stages() {  # name stage1_preset stage2_preset
  # A completed stage 1 is exported to policies/stage1/<name>-s1 (weights and manifest, about 0.5 MB): commit it,
  # and stage 2 starts from it in a later session on a machine that does not have RUNS_DIR.
  local name=$1 s1=$2 s2=$3
  local kept=$POLICIES/stage1/$name-s1  # a second `local`: the first's assignments are not seen within it
  if [[ -d $OUT/$name-s1 || ! -f $kept/weights.pt ]]; then
    train "$name-s1" "$s1" --set run.seed=0 --set run.max_agent_steps="$STAGE1_STEPS" --set run.max_wall_time_s=null
    [[ $(run_status "$OUT/$name-s1") == completed ]] || return 1
    $BIN policy export "$OUT/$name-s1" --name "$name-s1" --to "$POLICIES/stage1" --force
  fi
  if [[ -d $OUT/$name-s2 ]]; then
    train "$name-s2" "$s2" --set run.seed=0 --set run.max_wall_time_s="$STAGE2_S"
  else
    train "$name-s2" "$s2" --init-from "$kept" --set run.seed=0 --set run.max_wall_time_s="$STAGE2_S"
  fi
  $BIN policy export "$OUT/$name-s2" --name "$name" --force
}

more() {  # name stage2_preset [overrides...]: one more sitting of the shipped policy's stage 2
  local name=$1 s2=$2; shift 2
  # The run is named after the weights it starts from (a stop and a restart continue it; once exported, the
  # next sitting is a new run) and seeded by the sittings so far (its worlds are not the earlier sittings').
  local tag seed
  tag=$($PY -c "import json; print(json.load(open('$POLICIES/$name/manifest.json'))['weights_sha256'][:8])") || return 1
  seed=$($PY -c "from mapper_pbt.learning import policies
print(len(policies.lineage(policies.read_manifest('$POLICIES/$name'))))") || return 1
  local run=$name-s2-from-$tag
  local budget=(--set run.max_wall_time_s="$MORE_S")
  [[ -n $MORE_STEPS ]] && budget=(--set run.max_agent_steps="$MORE_STEPS" --set run.max_wall_time_s=null)
  if [[ -d $OUT/$run ]]; then
    train "$run" "$s2" --set run.seed="$seed" "${budget[@]}" "$@"
  else
    train "$run" "$s2" --init-from "$name" --set run.seed="$seed" "${budget[@]}" "$@"
  fi
  [[ $(run_status "$OUT/$run") == completed ]] || return 1
  $BIN policy export "$OUT/$run" --name "$name" --force
}

evaluate() {  # run_id suite method-args...: a new evaluation, or the rest of an interrupted one
  local run=$1 suite=$2; shift 2
  local mode=(); [[ -d $OUT/$run ]] && mode=(--resume)
  $BIN eval --suite "$suite" "$@" --output "$OUT" --run-id "$run" "${mode[@]}" "${episodes[@]}" \
    >> "$OUT/$run.log" 2>&1
}

episodes=(); [[ -n $EPISODES ]] && episodes=(--episodes "$EPISODES")
learned() { for n in $METHODS; do
  [[ $n != lra_star && -f $POLICIES/$n/weights.pt ]] && printf -- "--method %s " "$n"; done; }
planners() { for n in $METHODS; do [[ $n == lra_star ]] && printf -- "--method %s " "$n"; done; }

for step in $STEPS; do
  case $step in
    mapper) two_stages mapper jobs/stage1.yaml jobs/stage2.yaml ;;
    no-traj) two_stages mapper-no-traj jobs/ablation_no_traj.yaml jobs/ablation_no_traj_stage2.yaml ;;
    no-guid) two_stages mapper-no-guid jobs/ablation_no_guid.yaml jobs/ablation_no_guid_stage2.yaml ;;
    primal-star) two_stages primal-star jobs/primal_star.yaml jobs/primal_star_stage2.yaml ;;
    table1|goal-range)
      suite=jobs/eval/table1.yaml; [[ $step == goal-range ]] && suite=jobs/eval/goal_range.yaml
      if [[ -n $(planners)$(learned) ]]; then
        # shellcheck disable=SC2046
        evaluate "$step-sampled" "$suite" $(planners) $(learned)
      fi
      if [[ -n $(learned) ]]; then
        # shellcheck disable=SC2046
        evaluate "$step-greedy" "$suite" $(learned) --greedy
      fi ;;
    more-mapper) more mapper jobs/stage2.yaml ;;
    more-no-traj) more mapper-no-traj jobs/ablation_no_traj_stage2.yaml ;;
    more-no-guid) more mapper-no-guid jobs/ablation_no_guid_stage2.yaml ;;
    more-primal-star) more primal-star jobs/primal_star_stage2.yaml ;;
    # mapper-code's stage 2 as its first sitting ran it (docs/experiments/code_recipe/README.md): the mask, 4 members
    more-code) more mapper-code jobs/code_stage2.yaml --set model.mask_blocked_moves=true --set population.size=4 \
      --set population.worlds_per_worker=4 --set population.member_cpus=0.5 ;;
    pack)
      for run in table1-sampled table1-greedy goal-range-sampled goal-range-greedy; do
        [[ -d $OUT/$run ]] && $BIN report "$OUT/$run" --pack docs/results
      done
      make results ;;
    *) echo "unknown step $step"; exit 2 ;;
  esac
done
