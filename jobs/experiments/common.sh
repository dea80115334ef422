# shellcheck shell=bash
# Sourced by the experiment scripts beside it (recipe.sh, fig3.sh, paper_policies.sh): the environment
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
