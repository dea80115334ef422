"""``mapper-pbt render``: one episode written as an interactive replay page (.html), an animated GIF or an SVG.

Without ``--from-eval``, a new episode (:func:`render_new`): the config's first stage (or, with a learned
``--policy`` and no ``--config``, the world it was trained in), ``--map``/``--agents``/``--dynamic`` over it,
played by :func:`mapper_pbt.evaluation.episode.play`. With ``--from-eval RUN_DIR --setting S --episode N``
(:func:`render_row`), an eval row played again exactly by :func:`mapper_pbt.evaluation.replay.replay_row`,
refused unless its metrics equal the row's.
"""

from __future__ import annotations

from typing import Any

from ..config import load_config
from ..errors import ConfigError
from ..evaluation.episode import check_output, is_policy, load_controller, play, summary, write_episode
from ..evaluation.replay import is_null, replay_row
from ..learning import acting


def main(args: Any) -> int:
    """``mapper-pbt render``: with ``--from-eval``, an eval row replayed into a page, GIF or SVG; without it, a
    new episode."""
    if not getattr(args, "from_eval", None):
        return render_new(args)
    return render_row(args)


def render_new(args: Any) -> int:
    """``mapper-pbt render`` of a new episode (module doc)."""
    for name in ("setting", "episode", "method", "suite"):
        if getattr(args, name, None) is not None:
            raise ConfigError(f"--{name}: only with --from-eval RUN_DIR; expected --from-eval, or --policy, --map, "
                              "--seed for a new episode")
    policy = args.policy or "random"
    out = check_output(args.output or "episode.gif")
    config = load_config(args.config, args.overrides)
    env = config.stage_env(0)
    act = acting.parse(getattr(args, "act", None) or ())
    learned = policy not in ("random", "lra_star") and is_policy(policy)
    if act and not learned:
        raise ConfigError(f"--act: only for a learned policy; --policy {policy!r} is a planner or random")
    if args.config is None and learned:
        from ..learning.policy_io import load_checkpoint, training_env

        # a policy plays in the world layout it was trained in, acting as trained unless --act says otherwise
        env = training_env(load_checkpoint(policy, act))
    world_update: dict[str, Any] = {}
    if args.map:  # one map: it replaces a pool the config (or the policy's training) draws from
        world_update.update(map=args.map, map_pool=None, map_draw="per_world")
    if args.agents is not None:
        world_update["num_agents"] = args.agents
    if args.dynamic is not None:
        world_update["num_dynamic"] = args.dynamic
    if world_update:
        from ..config import WorldConfig, validate

        world = validate(WorldConfig, {**env.world.model_dump(), **world_update}, "render options")
        env = env.model_copy(update={"world": world})
    greedy = getattr(args, "greedy", False)
    controller = load_controller(policy, env, seed=args.seed, greedy=greedy, act=act)
    played = play(env, controller, seed=args.seed, max_steps=args.steps, trajectory=True)
    trajectory = played.trajectory
    learned = policy not in ("random", "lra_star")
    off = ""
    if learned:
        off = acting.label(getattr(getattr(controller, "checkpoint", None), "acting_override", ()) or ())
    title = f"{policy} on {env.world.map}, seed {args.seed}" + (f" [acting off-training: {off}]" if off else "")
    facts = {"policy": policy, "acting": ("greedy" if greedy else "sampled") if learned else "planner",
             **({"acting override": off} if off else {}),
             "map": env.world.map, "agents": env.world.num_agents, "dynamic obstacles": env.world.num_dynamic,
             "seed": args.seed, "result": summary(played.metrics)}
    write_episode(trajectory, out, title, facts, fps=args.fps, cell_px=args.cell_px)
    print(f"wrote {out} ({trajectory.steps + 1} frames; {summary(played.metrics)})")
    return 0


def render_row(args: Any) -> int:
    """``mapper-pbt render --from-eval RUN_DIR --setting S --episode N``: an eval row played again (module doc)."""
    if getattr(args, "act", None):
        raise ConfigError(f"--act {args.act[0]!r}: not with --from-eval (the row's acting_override says how its "
                          "episode was played); expected --act only for a new episode")
    if args.episode is None or args.setting is None:
        missing = "--setting" if args.setting is None else "--episode"
        raise ConfigError(f"{missing}: missing; expected --from-eval RUN_DIR --setting NAME --episode N")
    out = check_output(args.output or "episode.html")
    policy = args.policy if args.policy not in (None, "random") else None
    replayed = replay_row(args.from_eval, args.setting, args.episode, method=args.method,
                          greedy=True if args.greedy else None, suite=args.suite, policy=policy)
    row, played = replayed.row, replayed.played
    title = f"{row['method']} on {row['setting']}, episode {int(row['episode'])} (suite {row['suite']})"
    facts = {"method": row["method"], "acting": row.get("acting") or "planner",
             **({} if is_null(row.get("acting_override")) else {"acting override": row["acting_override"]}),
             "suite": row["suite"],
             "setting": row["setting"], "map": row["map"], "episode": int(row["episode"]), "seed": int(row["seed"]),
             "success": f"{row['success_rate']:.3f}", "collision rate": f"{row['collision_rate']:.3f}",
             "steps": int(row["steps"]), "replayed from": f"{args.from_eval} (metrics equal to the row)"}
    write_episode(played.trajectory, out, title, facts, fps=args.fps, cell_px=args.cell_px)
    print(f"wrote {out}: {replayed.label}, replayed with its recorded metrics ({summary(played.metrics)})")
    return 0
