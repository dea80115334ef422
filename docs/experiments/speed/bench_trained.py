"""``bench train``'s end-to-end loop (one in-process member) started from trained weights instead of a fresh
network, so that agents reach their goals as in a run's later generations (docs/experiments/speed/README.md).

    .venv/bin/python docs/experiments/speed/bench_trained.py CONFIG|- SECONDS [KEY=VALUE ...]

Weights: policies/mapper/weights.pt. Prints one JSON line: wall agent-steps/s, CPU-us per agent-step,
active share, mean success, updates.
"""

import json
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import torch

from mapper_pbt import results
from mapper_pbt.config import load_config
from mapper_pbt.learning.checkpoint import initial_weights_path
from mapper_pbt.population.member import Member


def main() -> None:
    torch.set_num_threads(1)
    config = load_config(None if sys.argv[1] == "-" else sys.argv[1], sys.argv[3:])
    config = config.model_copy(update={"evolution": config.evolution.model_copy(
        update={"interval_episodes": 10**9})})
    seconds = float(sys.argv[2])
    with tempfile.TemporaryDirectory(prefix="mapper-bench-") as run_dir:
        target = initial_weights_path(run_dir)
        Path(target).parent.mkdir(parents=True)
        shutil.copy("policies/mapper/weights.pt", target)
        member = Member(0, config, run_dir, "bench", 0)
        for timed in (False, True):  # a warm-up, then generation 0 again (a stopped generation is not saved)
            cpu = time.process_time()
            timer = threading.Timer(seconds if timed else 3.0, member.request_stop)
            timer.start()
            summary = member.run_generation(0, 0)
            timer.join()
            member.clear_stop()
            cpu = time.process_time() - cpu
        updates = results.read(run_dir, "updates")
    steps = summary.env_steps
    print(json.dumps({"agent_steps_per_s": steps / summary.wall_s, "cpu_us_per_agent_step": 1e6 * cpu / steps,
                      "active_share": float(updates.samples.sum()) / steps, "mean_success": summary.mean_success,
                      "updates": summary.updates}))


if __name__ == "__main__":
    main()
