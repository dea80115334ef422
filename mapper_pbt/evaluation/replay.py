"""An ``eval`` row played again, exactly: ``mapper-pbt render --from-eval RUN_DIR --setting S --episode N``.

    rows    = results.read(RUN_DIR, "eval")                 (local or object storage)
    row     = find_row(rows, setting, episode, method, greedy)     one line naming the field otherwise
    suite   = the suite file of the row's suite             (--suite FILE, else jobs/eval/<suite>.yaml)
    chunk   = suite.plan(that setting, that method)         eval's own derivation of the episode: world seed
                                                            (episode_seed), environment (method_env), weights
    row', played = suite.play_chunk_episode(chunk, N, seed, trajectory=True)     eval's own episode code
    refuse (ReplayMismatch, one line) unless row' measures what the row does (MEASURED)

A learned method's weights are the row's ``checkpoint`` when that file is still there, else the shipped
policy of the row's method name, else ``--policy``; when the row carries a ``weights_digest`` the weights
found must have it. Nothing here re-derives a seed or an environment: :mod:`mapper_pbt.evaluation.suite`
does, as it did for the row.
"""

from __future__ import annotations

import math
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from ..errors import ConfigError, MapperError
from ..learning import acting

#: The columns a replay must reproduce exactly (``step_time_ms`` is a timing, not a measurement).
MEASURED = ("steps", "success_rate", "all_success", "collision_rate", "collisions_static", "collisions_agent",
            "collisions_dynamic", "makespan", "sum_of_costs", "extra_time_ratio")

#: Where suite files are looked for by name: the working directory's, then the source checkout's.
SUITE_DIRS = (Path("jobs/eval"), Path(__file__).resolve().parents[2] / "jobs" / "eval")


class ReplayMismatch(MapperError):
    """The replayed episode does not measure what its row recorded."""


@dataclass(frozen=True)
class ReplayedRow:
    row: dict[str, Any]  # the eval row, as read
    replayed: dict[str, Any]  # the row the replay would have written
    played: Any  # episode.PlayedEpisode, with its trajectory
    chunk: Any  # suite.EvalChunk: the method, its environment and weights

    @property
    def label(self) -> str:
        return describe(self.row)


def describe(row: dict[str, Any]) -> str:
    acting = row.get("acting")
    method = f"{row['method']!r}" + (f" ({acting})" if isinstance(acting, str) else "")
    return f"method {method}, setting {row['setting']!r}, episode {int(row['episode'])}"


def is_null(value: Any) -> bool:
    """None, NaN or pandas' NA: a value a row does not hold."""
    return value is None or (isinstance(value, float) and math.isnan(value)) or value is pd.NA


def _values(rows: pd.DataFrame, column: str) -> list[str]:
    return sorted({str(v) for v in rows[column].astype(object) if not is_null(v)})


def find_row(rows: pd.DataFrame, setting: str, episode: int, method: str | None = None,
             greedy: bool | None = None, suite: str | None = None) -> dict[str, Any]:
    """The one eval row of (suite, setting, episode, method, acting); a ConfigError naming the field, the value
    and what the rows hold when there is not exactly one. ``greedy`` None: the method's only way of acting, or
    'sampled' when its rows have both; a planner's rows have none."""
    if not len(rows):
        raise ConfigError("--from-eval: no eval rows there; expected an eval run directory")
    if suite is not None:
        if suite not in set(rows["suite"].astype(str)):
            raise ConfigError(f"--suite: suite {suite!r} has no rows there; expected one of {_values(rows, 'suite')}")
        rows = rows[rows["suite"].astype(str) == suite]
    if setting not in set(rows["setting"].astype(str)):
        raise ConfigError(f"--setting {setting!r}: no rows of that setting; expected one of {_values(rows, 'setting')}")
    rows = rows[rows["setting"].astype(str) == setting]
    methods = _values(rows, "method")
    if method is None:
        if len(methods) != 1:
            raise ConfigError(f"--method: setting {setting!r} has rows of {len(methods)} methods; expected --method "
                              f"naming one of {methods}")
        method = methods[0]
    if method not in methods:
        raise ConfigError(f"--method {method!r}: setting {setting!r} has no rows of it; expected one of {methods}")
    rows = rows[rows["method"].astype(str) == method]
    actings = _values(rows, "acting")
    if actings:
        wanted = "greedy" if greedy else ("sampled" if greedy is False or len(actings) > 1 else actings[0])
        if wanted not in actings:
            raise ConfigError(f"--greedy: method {method!r} has no {wanted} rows in setting {setting!r}; expected "
                              f"{' or '.join(actings)} (" + ("--greedy" if "greedy" in actings else "without --greedy")
                              + ")")
        rows = rows[rows["acting"].astype(object) == wanted]
    episodes = sorted(int(e) for e in rows["episode"])
    found = rows[rows["episode"].astype(int) == int(episode)]
    if not len(found):
        shown = f"{episodes[0]}..{episodes[-1]}" if len(episodes) > 1 else str(episodes[0])
        raise ConfigError(f"--episode {episode}: method {method!r} has no row of episode {episode} in setting "
                          f"{setting!r}; expected one of {shown} ({len(episodes)} rows)")
    suites = _values(found, "suite")
    if len(suites) > 1:
        raise ConfigError(f"--from-eval: episode {episode} of setting {setting!r} has rows of suites {suites}; "
                          "expected --suite FILE naming one")
    if len(found) > 1:
        raise ConfigError(f"--from-eval: {len(found)} rows of {describe(found.iloc[0].to_dict())} (runs "
                          f"{_values(found, 'run_id')}); expected one")
    row = {k: (None if is_null(v) else v) for k, v in found.iloc[0].to_dict().items()}
    if row["status"] != "ok":
        raise ConfigError(f"--from-eval: {describe(row)} failed when it was played ({row.get('error')}); expected "
                          "a row with status ok")
    return row


def suite_file(name: str, given: str | None = None) -> Path:
    """The suite file of suite ``name``: ``given`` (``--suite``), else ``jobs/eval/<name>.yaml``."""
    if given is not None:
        return Path(given)
    for folder in SUITE_DIRS:
        if (folder / f"{name}.yaml").is_file():
            return folder / f"{name}.yaml"
    raise ConfigError(f"--from-eval: the rows are of suite {name!r}, whose file is not in "
                      f"{' or '.join(str(d) for d in SUITE_DIRS)}; expected --suite FILE")


def _method_spec(row: dict[str, Any], policy: str | None) -> str:
    """Where the row's method is: the builtin's name, or the weights (module doc)."""
    from ..learning.policies import is_name
    from ..results.storage import location
    from .suite import BUILTIN_METHODS

    if row["checkpoint"] is None:
        if row["method"] not in BUILTIN_METHODS:
            raise ConfigError(f"--from-eval: {describe(row)} has no checkpoint and is not one of "
                              f"{list(BUILTIN_METHODS)}; expected a row eval wrote")
        return str(row["method"])
    if policy is not None:
        return policy
    if location(str(row["checkpoint"])).exists():
        return str(row["checkpoint"])
    if is_name(str(row["method"])):
        return str(row["method"])
    raise ConfigError(f"--from-eval: {describe(row)} was played by {row['checkpoint']!r}, which is not there, and "
                      f"{row['method']!r} is not a shipped policy; expected --policy PATH with those weights")


def eval_chunk(row: dict[str, Any], suite_path: Path, policy: str | None = None):
    """The EvalChunk ``eval`` would play the row's episode in, from ``suite.plan`` itself."""
    import dataclasses

    from .suite import Method, load_suite, plan

    suite = load_suite(suite_path)
    if suite.name != row["suite"]:
        raise ConfigError(f"--suite {str(suite_path)!r}: its name is {suite.name!r}, the row's suite is "
                          f"{row['suite']!r}; expected that suite's file")
    setting = next((s for s in suite.settings if s.name == row["setting"]), None)
    if setting is None:
        raise ConfigError(f"--suite {str(suite_path)!r}: no setting {row['setting']!r}; expected the suite file the "
                          "evaluation ran")
    episode = int(row["episode"])
    one = suite.model_copy(update={"settings": (setting.model_copy(update={"episodes": episode + 1}),),
                                   "episodes_per_chunk": episode + 1})
    spec = _method_spec(row, policy)
    override = row.get("acting_override")  # the row acted otherwise than trained: replay it that way
    act = () if is_null(override) else acting.parse(str(override).split(", "), "the row's acting_override")
    (chunk,) = plan(one, [Method(str(row["method"]), spec)], str(row.get("run_id") or "replay"),
                    greedy=row.get("acting") == "greedy", act=act).chunks
    seed = dict(chunk.episodes)[episode]
    world = chunk.env.world
    played_as = (row["map"], int(row["num_agents"]), int(row["num_dynamic"]), int(row["seed"]))
    planned = (setting.map, world.num_agents, world.num_dynamic, seed)
    if played_as != planned:
        raise ConfigError(f"--suite {str(suite_path)!r}: {describe(row)} is (map, agents, dynamic, seed) {planned} "
                          f"there, the row was played as {played_as}; expected the suite file the evaluation ran")
    digest = row.get("weights_digest")
    if digest is not None and chunk.weights_digest != digest:
        raise ConfigError(f"--from-eval: the weights of {spec!r} (digest {str(chunk.weights_digest)[:12]}) are not "
                          f"the ones {describe(row)} measured (digest {digest[:12]}); expected --policy PATH with "
                          "those weights")
    return dataclasses.replace(chunk, episodes=((episode, seed),))


def _same(a: Any, b: Any) -> bool:
    if is_null(a) or is_null(b):
        return is_null(a) and is_null(b)
    if isinstance(a, bool) or isinstance(b, bool):
        return bool(a) == bool(b)
    return float(a) == float(b)


def differences(row: dict[str, Any], replayed: dict[str, Any]) -> list[str]:
    """'column replayed (row recorded)' for each MEASURED column that differs."""
    out = []
    for column in MEASURED:
        if column in row and not _same(replayed.get(column), row.get(column)):
            out.append(f"{column} {replayed.get(column)!r} (row {row.get(column)!r})")
    return out


def replay_row(run_dir: str, setting: str, episode: int, method: str | None = None, greedy: bool | None = None,
               suite: str | None = None, policy: str | None = None) -> ReplayedRow:
    """Find the row, play its episode again as eval did, with its trajectory; ReplayMismatch when the replay
    measures otherwise (module doc)."""
    from ..results.run_dir import RunDir
    from ..results.tables import read
    from .suite import load_chunk_policy, load_suite, play_chunk_episode

    where = RunDir.of(run_dir)
    if not where.is_dir():
        raise ConfigError(f"--from-eval {run_dir!r}: not a directory; expected an eval run directory (local or "
                          "object storage)")
    suite_name = load_suite(suite).name if suite is not None else None
    row = find_row(read(where, "eval"), setting, episode, method, greedy, suite_name)
    chunk = eval_chunk(row, suite_file(str(row["suite"]), suite), policy)
    ((_, seed),) = chunk.episodes
    replayed, played = play_chunk_episode(chunk, int(row["episode"]), seed, load_chunk_policy(chunk), trajectory=True)
    changed = differences(row, replayed)
    if changed:
        raise ReplayMismatch(f"--from-eval: the replay of {describe(row)} (seed {seed}) differs from its row: "
                             f"{', '.join(changed)}; expected the same episode (the world, the planner or the "
                             "policy changed since the row was written)")
    return ReplayedRow(row, replayed, played, chunk)


def replay_command(run_dir: str, row: dict[str, Any], output: str | None = None) -> str:
    """The command that replays ``row`` of ``run_dir`` into a page (for the report's worst episodes)."""
    words = ["mapper-pbt", "render", "--from-eval", str(run_dir), "--setting", str(row["setting"]),
             "--episode", str(int(row["episode"])), "--method", str(row["method"])]
    if row.get("acting") == "greedy":
        words.append("--greedy")
    words += ["--output", output or f"{row['setting']}-{row['method']}-{int(row['episode'])}.html"]
    return shlex.join(words)

