"""``mapper-pbt eval``: every method on a fixed, seeded suite, in parallel on Ray (or ``--workers 0`` in this
process), one ``eval`` row per episode; ``--resume`` plays only the episodes whose rows are not there yet. What
it plays and how is :mod:`mapper_pbt.evaluation.suite`."""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

from .. import run_ids
from ..errors import ConfigError
from ..evaluation.suite import (
    Progress,
    check_fresh,
    load_suite,
    parse_method,
    plan,
    remaining,
    run_plan,
    summarize,
    warm_kernels,
)
from ..learning import acting
from ..results.files import check_writable
from ..results.run_dir import RunDir
from ..results.tables import ResultWriter, read


def main(args: Any) -> int:
    """``mapper-pbt eval --suite FILE --method M ...`` (:mod:`mapper_pbt.evaluation.suite`'s doc); the exit status."""
    suite = load_suite(args.suite).with_episodes(args.episodes)
    methods = [parse_method(m) for m in args.method]
    act = acting.parse(getattr(args, "act", None) or ())
    if act and all(m.builtin for m in methods):
        raise ConfigError(f"--act {acting.label(act)!r}: only learned policies act as they were trained; the "
                          f"methods given ({', '.join(m.name for m in methods)}) are planners or random")
    if act:  # acting otherwise than trained is its own method: its rows never mix with the trained acting's
        methods = [m if m.builtin else dataclasses.replace(m, name=f"{m.name} [acting: {acting.label(act)}]")
                   for m in methods]
    run_id = args.run_id or time.strftime("eval-%Y%m%d-%H%M%S")
    if not run_ids.is_valid(run_id):
        raise ConfigError(f"--run-id {run_id!r}: expected {run_ids.EXPECTED}")
    if args.workers is not None and args.workers < 0:
        raise ConfigError(f"--workers {args.workers}: expected >= 0 (0 = in this process, no Ray)")
    flush_s = getattr(args, "flush_s", 30.0)
    if not (math.isfinite(flush_s) and flush_s >= 0):
        raise ConfigError(f"--flush-s {flush_s:g}: expected a number of seconds >= 0")
    run_dir = RunDir.under(args.output, run_id)  # every path of the evaluation, built once
    if args.greedy and args.sample:
        raise ConfigError("--greedy and --sample: expected one (learned policies sample by default)")
    resume = getattr(args, "resume", False)
    if resume and not args.run_id:
        raise ConfigError("--resume: expected --run-id RUN_ID, the evaluation to continue")
    if not resume:
        check_fresh(run_dir, suite.name, methods, greedy=args.greedy)
    the_plan = plan(suite, methods, run_id, greedy=args.greedy, act=act)
    if resume:
        if not run_dir.is_dir():
            raise ConfigError(f"--resume {run_id!r}: {str(run_dir)!r} does not exist; expected an earlier "
                              "evaluation's run directory (drop --resume to start one)")
        whole = the_plan.episodes
        before = read(run_dir, "eval")
        the_plan = remaining(the_plan, before)
        print(f"resuming {run_id}: {whole - the_plan.episodes} of the plan's {whole} episodes are there already",
              flush=True)
        if not the_plan.chunks:
            print(summarize(before[before["suite"] == suite.name].to_dict("records"), suite))
            return 0
    check_writable(run_dir.root)  # after the plan's checks (which write nothing), before Ray
    where = "in this process" if args.workers == 0 else "on Ray"
    print(f"eval {run_id}: suite {suite.name!r}, {len(suite.settings)} settings x {len(methods)} methods "
          f"({', '.join(m.name for m in methods)}; learned policies {'greedy' if args.greedy else 'sampled'}), "
          f"{the_plan.episodes} episodes in {len(the_plan.chunks)} "
          f"chunks {where}; results in {run_dir.table('eval')}", flush=True)
    warm_kernels()
    writer = ResultWriter(run_dir, run_id, "eval")
    outcome = run_plan(the_plan, writer, address=args.address, workers=args.workers,
                       progress=Progress(the_plan.episodes), flush_every_s=flush_s)
    earlier = before[before["suite"] == suite.name].to_dict("records") if resume else []
    print(summarize(earlier + outcome["rows"], suite))  # a resumed evaluation: every sitting's rows
    wall, steps = outcome["wall_s"], outcome["agent_steps"]
    episodes = len(outcome["rows"])
    wall = max(wall, 1e-9)
    print(f"throughput: {steps / wall:,.0f} agent-steps/s ({steps:,} agent-steps, {episodes} episodes in "
          f"{wall:.1f} s, {60 * episodes / wall:.1f} episodes/min); in the workers "
          f"{outcome['decide_s']:.1f} s deciding, {outcome['world_s']:.1f} s stepping worlds")
    return 0
