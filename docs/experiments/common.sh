# shellcheck shell=bash
# Sourced by the experiment run scripts in the folders beside it (recipe/, fig3/, code_recipe/, paper_policies/;
# each `cd`s to the repository root first): the environment
# every long run needs on a shared machine, and the status of a run directory.
# RAY_worker_niceness=0: Ray starts workers at niceness 15, which starves a run on a machine doing anything else
export OMP_NUM_THREADS=1 RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 RAY_worker_niceness=0
# shellcheck disable=SC2034  # BIN is for the scripts that source this file
BIN=${MAPPER_PBT:-.venv/bin/mapper-pbt}
PY=${PYTHON:-.venv/bin/python}

run_status() {  # run_status RUN_DIR -> completed | running | stopped | failed | none (no manifest)
  $PY -c "from mapper_pbt import results
m = results.read('$1', 'run'); print(m.status.iloc[0] if len(m) else 'none')" 2>/dev/null || echo none
}

budget_run() {  # budget_run OUT RUN PRESET SEED BUDGET [--set ...]: train RUN to BUDGET agent-steps (the population's
  # total), resuming it when its directory exists; a completed run is skipped. Its log: OUT/RUN.log
  local out=$1 run=$2 preset=$3 seed=$4 budget=$5 status rc
  shift 5
  status=$(run_status "$out/$run")
  if [[ $status == completed ]]; then echo "skip $run (completed)"; return 0; fi
  local mode=(--run-id "$run"); [[ -d $out/$run ]] && mode=(--resume "$run")
  echo "$(date -u +%FT%TZ) start $run ($status)"
  $BIN train "$preset" --output "$out" "${mode[@]}" --quiet "$@" \
    --set run.seed="$seed" --set run.max_agent_steps="$budget" --set run.max_wall_time_s=null > "$out/$run.log" 2>&1
  rc=$?  # before the echo: its $(date) would reset $?
  echo "$(date -u +%FT%TZ) end $run rc=$rc"
}
