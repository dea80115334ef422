"""The ``mapper-pbt`` command: train, check, eval, bench, render, policy, report, maps (``--version``).

Every error a user can cause ends as one line ``error: ...`` naming the field, the value and what was expected,
with exit status 2; no traceback from inside the library.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from .errors import MapperError


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train a population (embedded local Ray, or --address / RAY_ADDRESS)")
    p.add_argument("config", help="YAML config file (see jobs/)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set population.size=8 (repeatable)")
    p.add_argument("--run-id", help="run id (default: a timestamp; under `ray job submit`, the submission id)")
    p.add_argument("--output", help="results directory or object-store URI, e.g. s3://bucket/prefix (default: "
                   "the config's run.output)")
    p.add_argument("--address", help="Ray cluster address (default: RAY_ADDRESS, else an embedded local Ray)")
    p.add_argument("--resume", metavar="RUN_ID", help="continue RUN_ID from its last complete generation "
                   "(also a run directory copied from another machine into --output)")
    p.add_argument("--init-from", metavar="POLICY_OR_RUN",
                   help="start every member from these weights: a shipped policy (mapper, ...), a run "
                        "directory (its best member of the latest complete generation) or a member checkpoint")
    p.add_argument("--quiet", action="store_true", help="no per-generation progress lines")


def _add_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="evaluate methods on a fixed, seeded suite")
    p.add_argument("--suite", required=True, help="suite YAML (see jobs/eval/)")
    p.add_argument("--method", action="append", required=True,
                   help="'lra_star', 'random', a shipped policy (mapper, mapper-no-traj, mapper-no-guid, "
                        "primal-star, mapper-general), a checkpoint file or run directory, or NAME=SPEC (repeatable)")
    p.add_argument("--output", default="results", help="results directory or object-store URI (s3://...)")
    p.add_argument("--run-id", help="run id of this evaluation")
    p.add_argument("--address", help="Ray cluster address (default: RAY_ADDRESS, else an embedded local Ray)")
    p.add_argument("--episodes", type=int, help="override the episodes per setting")
    p.add_argument("--greedy", action="store_true",
                   help="learned policies take the most likely action (default: sampled, as the paper's "
                        "stochastic policy; the `acting` column says which)")
    p.add_argument("--sample", action="store_true", help="sample actions (the default; kept for old scripts)")
    p.add_argument("--act", action="append", metavar="FIELD=VALUE",
                   help="learned policies act otherwise than they were trained (guidance.mode, "
                        "guidance.carrot_lookahead, model.mask_blocked_moves, observation.trail_order, ...; "
                        "repeatable): each becomes the method 'NAME [acting: ...]' and its rows carry "
                        "acting_override. Default: every policy acts as it was trained")
    p.add_argument("--workers", type=int, default=None, help="parallel episode workers (default: CPUs)")
    p.add_argument("--flush-s", type=float, default=30.0, metavar="S",
                   help="seconds between writes of the finished episodes' rows (default 30): what a killed "
                        "eval plays again on --resume")
    p.add_argument("--resume", action="store_true",
                   help="continue the evaluation --run-id names: play only the episodes whose rows are not there "
                        "yet (after a stop, on another machine with the run copied over, or with more --episodes)")


def _add_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks: env (world stepping), train (learner bound vs end to end), "
                       "population (a generation's cost as N grows), eval (a policy's evaluation episodes) "
                       "or render (the replay page in headless Chromium)")
    bsub = p.add_subparsers(dest="bench", required=True)
    e = bsub.add_parser("env", help="time world stepping with random actions")
    e.add_argument("--map", default="32_32")
    e.add_argument("--agents", type=int, default=20)
    e.add_argument("--dynamic", type=int, default=30)
    e.add_argument("--seconds", type=float, default=10.0)
    e.add_argument("--worlds", type=int, default=1, help="worlds stepped together (default 1)")
    e.add_argument("--goal-range", type=int, default=None)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--pool", action="append", default=[], metavar="MAP",
                   help="a map_pool entry (repeatable; replaces --map): names, .map files, generate: specs")
    e.add_argument("--map-draw", choices=("per_world", "per_episode"), default="per_world",
                   help="world.map_draw: per_episode draws a new map every episode (from --pool or --map)")
    e.add_argument("--against", metavar="MAP", help="also time this fixed map (map_draw per_world), alternated "
                   "with the first setting --repeats times; CPU-time medians and their ratio")
    e.add_argument("--repeats", type=int, default=5, help="alternations with --against (default 5)")
    e.add_argument("--pogema", action="store_true", help="also time POGEMA (from .venv-pogema, see README)")
    e.add_argument("--pogema-python", help="python of a venv with pogema installed")
    e.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    t = bsub.add_parser("train", help="network bound vs end-to-end A2C agent-steps/s of one member")
    t.add_argument("--config", default=None, help="config YAML (default: the stage-1 defaults)")
    t.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    t.add_argument("--seconds", type=float, default=20.0)
    t.add_argument("--init-from", metavar="POLICY_OR_RUN",
                   help="start the end-to-end member(s) from these weights, as train --init-from: a shipped policy "
                        "(mapper, ...), a run directory or a member checkpoint (default: a fresh network)")
    t.add_argument("--json", action="store_true")
    o = bsub.add_parser("population", help="what a generation of the paper's scheme (shared) costs as the "
                        "population grows: time per phase, bytes moved, memory per member, agent-steps/s per core")
    o.add_argument("--sizes", default="4,8,16,32", help="population sizes, comma-separated (default 4,8,16,32)")
    o.add_argument("--generations", type=int, default=3, help="generations per size, the first a warm-up "
                   "(default 3)")
    o.add_argument("--config", default=None, help="config YAML under the bench's small worlds (default: none)")
    o.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    o.add_argument("--members-per-actor", default=None, metavar="K[,K...]",
                   help="population.members_per_actor: K members hosted in one actor process; several values "
                        "(1,4) run every size with each, one after the other (default: the config's, 1)")
    o.add_argument("--address", default=None, help="a Ray cluster (GCS host:port); default: an embedded Ray")
    o.add_argument("--local", action="store_true", help="every member in this one process (LocalHandles, no "
                   "Ray): the algorithm's cost without a process per member")
    o.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    v = bsub.add_parser("eval", help="a learned policy's evaluation episodes: the evaluation controller against "
                        "an earlier path (--before), alternated")
    v.add_argument("--method", default="mapper", help="a shipped policy name, policy directory, run directory "
                   "or checkpoint file (default: mapper)")
    v.add_argument("--map", default="60_65_easy")
    v.add_argument("--agents", type=int, default=70)
    v.add_argument("--dynamic", type=int, default=100)
    v.add_argument("--goal-range", type=int, default=None, help="default: goals anywhere (Table I)")
    v.add_argument("--time-limit", type=int, default=None, help="default: the world's rule (4 x longest A*)")
    v.add_argument("--episodes", type=int, default=2, help="seeded episodes per timing (default 2)")
    v.add_argument("--repeats", type=int, default=3, help="alternations of the two paths (default 3)")
    v.add_argument("--seed", type=int, default=0, help="first episode seed")
    v.add_argument("--greedy", action="store_true", help="argmax actions (default: sampled, as eval)")
    v.add_argument("--before", default="nchw",
                   help="the path compared with: nchw (the network in NCHW memory format, as evaluation ran "
                        "before 2026-12-22; default) or full-forward (a forward over every agent, resting ones too)")
    v.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    r = bsub.add_parser("render", help="the replay page of one episode: its size, and its frame rate in headless "
                        "Chromium (requestAnimationFrame, one step a frame)")
    r.add_argument("--map", default="120_130")
    r.add_argument("--agents", type=int, default=150)
    r.add_argument("--dynamic", type=int, default=40)
    r.add_argument("--steps", type=int, default=512, help="the episode's length (its time limit; default 512)")
    r.add_argument("--policy", default="random", help="'random' (default: the most movement), 'lra_star' or a policy")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--seconds", type=float, default=5.0, help="how long the frame rate is measured")
    r.add_argument("--zoom", type=int, default=1, choices=(1, 2, 3, 4), help="the page's zoom while measuring")
    r.add_argument("--keep", metavar="FILE.html", help="also keep the page here")
    r.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def _add_render(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="play one episode and write it as an interactive replay page (.html), an "
                       "animated GIF or an SVG (headless); --from-eval replays an eval row exactly")
    p.add_argument("--output", "--out", dest="output", default=None,
                   help="output file: .html (the replay page: play, pause, step, follow an agent), .gif or .svg "
                        "(default: episode.gif, with --from-eval episode.html; --out: the old name, still accepted)")
    p.add_argument("--config", default=None, help="config YAML whose env (first stage) to use")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--map", help="map name or .map path (overrides the config)")
    p.add_argument("--agents", type=int)
    p.add_argument("--dynamic", type=int)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=None, help="at most this many steps")
    p.add_argument("--policy", default=None,
                   help="'random' (default), 'lra_star', a shipped policy (mapper, ...), or a checkpoint file / run "
                        "directory of a trained policy; with --from-eval: the weights, when the row's are not there")
    p.add_argument("--greedy", action="store_true", help="a learned policy takes the most likely action "
                   "(default: sampled); with --from-eval: the method's greedy rows")
    p.add_argument("--act", action="append", metavar="FIELD=VALUE",
                   help="a learned policy acts otherwise than it was trained (as eval --act; the title says so)")
    p.add_argument("--cell-px", type=int, default=None, help="pixels per cell of a GIF or SVG (default: from the "
                   "map's size, about 720 pixels a side)")
    p.add_argument("--fps", type=int, default=8)
    p.add_argument("--from-eval", metavar="RUN_DIR", help="replay an eval row: the episode it recorded, with the "
                   "same seeds, acting and weights; refused when the replay's metrics differ from the row's")
    p.add_argument("--setting", help="with --from-eval: the row's setting")
    p.add_argument("--episode", type=int, help="with --from-eval: the row's episode index")
    p.add_argument("--method", help="with --from-eval: the row's method (needed when the setting has several)")
    p.add_argument("--suite", help="with --from-eval: the suite file the evaluation ran (default: "
                   "jobs/eval/<the rows' suite>.yaml)")


def _add_policy(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("policy", help="shipped policies: export a trained run into policies/<name>/, list them")
    psub = p.add_subparsers(dest="policy_command", required=True)
    e = psub.add_parser("export", help="write a run's best member of its latest complete generation to "
                        "policies/<name>/ (weights.pt + manifest.json)")
    e.add_argument("run_dir", help="a run directory or a member checkpoint file")
    e.add_argument("--name", required=True, help="policy name: mapper, mapper-no-traj, mapper-no-guid, "
                   "primal-star, mapper-general, or another")
    e.add_argument("--to", help="policies directory (default: $MAPPER_PBT_POLICIES, else the checkout's policies/)")
    e.add_argument("--force", action="store_true", help="replace an existing policies/<name>/")
    lst = psub.add_parser("list", help="the shipped policies and whether each is present")
    lst.add_argument("--root", help="policies directory (default: $MAPPER_PBT_POLICIES or policies/)")
    lst.add_argument("--json", action="store_true")


def _add_check(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="check a config before anything starts: every field, every stage's map and "
                       "task placement; print each stage's effective configuration")
    p.add_argument("config", help="YAML config file (see jobs/)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, as for train (repeatable)")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(prog="mapper-pbt", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"mapper-pbt {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_train(sub)
    _add_check(sub)
    _add_eval(sub)
    _add_bench(sub)
    _add_render(sub)
    _add_policy(sub)
    r = sub.add_parser("report", help="execute the analysis notebooks on a run and write figures and a summary")
    r.add_argument("run_dir")
    r.add_argument("--output", "--out", dest="output",
                   help="output directory (default: <run_dir>/report; --out: the old name, still accepted)")
    r.add_argument("--markdown", help="write the summary here instead of <output>/summary.md (make results: "
                   "docs/results.md)")
    r.add_argument("--wait-maps", type=int, default=1, metavar="N",
                   help="replay the N worst episodes of each setting and method of the eval rows to draw where agents "
                        "waited (a heat map per setting; default 1, 0: none)")
    r.add_argument("--pack", metavar="DIR", help="instead: copy run_dir's eval rows into DIR/<suite>/ as one "
                   "Parquet file per setting (the compact form kept in docs/results/)")
    _add_maps(sub)
    return parser


def _add_maps(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("maps", help="the bundled maps (list), procedural maps (generate)")
    msub = p.add_subparsers(dest="maps_command")  # no subcommand: list, as before
    msub.add_parser("list", help="the bundled maps, their sizes and obstacle shares")
    g = msub.add_parser("generate", help="write a procedural map (warehouse, random, rooms) as a .map file")
    g.add_argument("kind", help="warehouse, random or rooms")
    g.add_argument("--seed", type=int, default=0, help="the map's seed (the same seed gives the same map)")
    g.add_argument("--param", dest="params", action="append", default=[], metavar="NAME=VALUE",
                   help="a generator parameter, a number or a LOW,HIGH range, e.g. --param height=41 "
                        "--param shelf_length=4,8 (repeatable; see `maps generate KIND --list-params`)")
    g.add_argument("--agents", type=int, default=0, help="check that a task of this many agents can be placed")
    g.add_argument("--dynamic", type=int, default=0, help="... and this many dynamic obstacles")
    g.add_argument("--output", help="the .map file to write (default: print the map)")
    g.add_argument("--list-params", action="store_true", help="print the kind's parameters and defaults")


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    args = build_parser().parse_args(argv)
    try:
        code = _dispatch(args)
        sys.stdout.flush()  # here, not at exit, so that a reader gone away is caught below
        return code
    except MapperError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of stdout went away (`mapper-pbt policy list | head -3`): stop quietly, as coreutils do
        # (status 128 + SIGPIPE), and keep the interpreter's last flush from tracing back.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


#: The commands whose module (``mapper_pbt.commands.<verb>``, imported when the command runs, so ``--help`` and a
#: light command stay fast) has the command's ``main(args)``; ``bench``'s module is ``commands.bench.<subcommand>``.
_COMMANDS = ("train", "check", "eval", "render", "policy", "report", "maps", "bench")


def _dispatch(args: argparse.Namespace) -> int:
    """Run the subcommand ``args`` names; its exit status."""
    if args.command not in _COMMANDS:
        return 1
    module_name = f"bench.{args.bench}" if args.command == "bench" else args.command
    module = importlib.import_module(f".commands.{module_name}", __package__)
    return module.main(args)


if __name__ == "__main__":
    sys.exit(main())
