"""The report of ``mapper-pbt report RUN_DIR [--output DIR]`` (:mod:`mapper_pbt.commands.report`): execute the
analysis notebooks on a run, save their figures and write a markdown summary. The data shaping the notebooks
share is :mod:`mapper_pbt.analysis.frames`.

    runs     = find_runs(RUN_DIR)         RUN_DIR itself when it holds results tables, else its subdirectories
                                          that do (a results/ directory of several runs: one comparison)
    plan     = the notebooks whose tables are present:
                 learning_curves   episodes            success, return and collisions per generation (Fig. 3)
                 lineage           selection           who copied whom, and p_replace
                 table1            eval                mean success per method x setting beside Table I
                 goal_range        eval, >= 2 goal ranges in a suite    success against goal range (Fig. 4)
                 replay            checkpoints          one episode of the latest run's policy, as a GIF
    execute each with nbclient (a fresh kernel each, a timeout per cell, no network): the parameters
        are injected as a cell after the notebook's ``parameters`` cell, so every path is the report's
    OUT_DIR/<notebook>.ipynb (executed, with outputs), OUT_DIR/<notebook>*.png, OUT_DIR/summary.md (or
        --markdown PATH: ``make results`` writes docs/results.md from the packed rows in docs/results/)

``--pack OUT``: copy the eval rows of RUN_DIR into OUT/<suite>/eval/, one Parquet file per setting, the
compact form committed under docs/results/ (``mapper-pbt report results/table1 --pack docs/results``).

nbclient and nbformat (the ``dev`` extra) are imported only when a report is run.
"""

from __future__ import annotations

import copy
import datetime as dt
import json
import math
import os
import re
import shutil
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from .analysis.frames import (
    ReportError,
    RunInfo,
    eval_summary,
    find_runs,
    generation_table,
    goal_range_suites,
    markdown_table,
    method_columns,
    read_runs,
    slug,
)
from .analysis.pack import acting_key, mixed_weights, pack_eval  # noqa: F401 - mixed_weights: part of this API
from .evaluation.replay import replay_command
from .results import tables as results
from .results.storage import location

#: Where the notebooks live: ``analysis/`` of the source checkout (``pip install -e .``), or
#: ``$MAPPER_ANALYSIS_DIR``.
ANALYSIS_DIR = Path(os.environ.get("MAPPER_ANALYSIS_DIR") or Path(__file__).resolve().parents[1] / "analysis")
KERNEL_NAME = "python3"  # ipykernel's own spec; jupyter_client runs it with this interpreter
CELL_TIMEOUT_S = 600

# ---------------------------------------------------------------------- the notebooks to run
@dataclass
class NotebookJob:
    name: str  # analysis/<name>.ipynb
    parameters: dict[str, Any]
    why: str
    status: str = "pending"  # ok, failed
    error: str = ""
    seconds: float = 0.0
    outputs: list[Path] = field(default_factory=list)


def _notebook_path(path: Any) -> str:
    """A run's path as a notebook parameter: local paths absolute (the notebooks run in their own working
    directory, so `make results`' relative docs/results would not resolve there), URIs as they are."""
    return str(Path(path).resolve()) if isinstance(path, Path) else str(path)


def plan_notebooks(runs: Sequence[RunInfo], out_dir: Path) -> list[NotebookJob]:
    """The notebooks that apply to the tables present, with their parameters."""
    out = _notebook_path(out_dir)
    training = [r for r in runs if r.is_training]
    evals = [r for r in runs if "eval" in r.tables]
    jobs: list[NotebookJob] = []
    with_episodes = [_notebook_path(r.path) for r in training if "episodes" in r.tables]
    if with_episodes:
        jobs.append(NotebookJob("learning_curves", {"RUN_DIRS": with_episodes, "OUT_DIR": out},
                                f"episodes table in {len(with_episodes)} run(s)"))
    with_selection = [_notebook_path(r.path) for r in training if "selection" in r.tables]
    if with_selection:
        jobs.append(NotebookJob("lineage", {"RUN_DIRS": with_selection, "OUT_DIR": out},
                                f"selection table in {len(with_selection)} run(s)"))
    if evals:
        eval_dirs = [_notebook_path(r.path) for r in evals]
        jobs.append(NotebookJob("table1", {"EVAL_DIRS": eval_dirs, "OUT_DIR": out},
                                f"eval table in {len(evals)} director{'y' if len(evals) == 1 else 'ies'}"))
        sweeps = goal_range_suites(read_runs(evals, "eval"))
        if sweeps:
            jobs.append(NotebookJob("goal_range", {"EVAL_DIRS": eval_dirs, "OUT_DIR": out},
                                    f"goal-range sweep in suite(s) {', '.join(sweeps)}"))
    with_checkpoint = [r for r in training if r.has_checkpoint]
    if with_checkpoint:
        latest = max(with_checkpoint, key=lambda r: (_start_time(r), str(r.path)))
        jobs.append(NotebookJob("replay", {"POLICY": str(latest.path), "RUN_DIR": str(latest.path), "OUT_DIR": out},
                                f"checkpoint of run {latest.run_id}"))
    return jobs


def _start_time(run: RunInfo) -> float:
    start = (run.manifest or {}).get("start_time")
    return start.timestamp() if start is not None and not pd.isna(start) else 0.0


def inject_parameters(notebook: Any, parameters: Mapping[str, Any]) -> Any:
    """A copy of ``notebook`` with a cell setting ``parameters`` right after its ``parameters``-tagged cell (or
    first, when no cell is tagged), tagged ``injected-parameters`` (papermill's convention)."""
    import nbformat

    notebook = copy.deepcopy(notebook)
    source = "# Parameters injected by `mapper-pbt report`\n" + "".join(
        f"{name} = {value!r}\n" for name, value in parameters.items())
    cell = nbformat.v4.new_code_cell(source, metadata={"tags": ["injected-parameters"]})
    cells = notebook.cells
    cells[:] = [c for c in cells if "injected-parameters" not in c.get("metadata", {}).get("tags", [])]
    at = next((i + 1 for i, c in enumerate(cells) if "parameters" in c.get("metadata", {}).get("tags", [])), 0)
    cells.insert(at, cell)
    return notebook


def kernel_env() -> dict[str, str]:
    """The environment of a notebook kernel: headless matplotlib, one thread per library on shared cores."""
    env = dict(os.environ)
    env.update(MPLBACKEND="Agg", OMP_NUM_THREADS=env.get("OMP_NUM_THREADS", "1"), PYDEVD_DISABLE_FILE_VALIDATION="1")
    return env


def execute_notebook(name: str, parameters: Mapping[str, Any], out_dir: str | os.PathLike[str],
                     timeout: int = CELL_TIMEOUT_S, analysis_dir: str | os.PathLike[str] | None = None,
                     kernel_name: str = KERNEL_NAME, startup_timeout: int = 120) -> Path:
    """Execute ``analysis/<name>.ipynb`` with ``parameters`` in a fresh kernel whose working directory is
    ``out_dir``; the executed notebook is written to ``out_dir/<name>.ipynb`` even when a cell fails (the
    error is then raised again, as nbclient's CellExecutionError)."""
    try:
        import nbformat
        from nbclient import NotebookClient
    except ImportError as error:
        raise ReportError(f"report: {error.name} is not installed; expected the dev extra (pip install -e .[dev])"
                          ) from None
    source = Path(analysis_dir or ANALYSIS_DIR) / f"{name}.ipynb"
    if not source.is_file():
        raise ReportError(f"notebook {str(source)!r}: not found; expected the analysis/ notebooks of a source "
                          "checkout (pip install -e .), or MAPPER_ANALYSIS_DIR")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    notebook = inject_parameters(nbformat.read(source, as_version=4), parameters)
    from traitlets.config import Config

    # IPC transport (unix sockets under an absolute temporary path): no TCP port open on a shared machine, and
    # no "running over TCP without encryption" warning from the kernel. nbclient owns (and shuts down) the kernel.
    sockets = Path(tempfile.mkdtemp(prefix="mapper-report-kernel-"))
    config = Config()
    config.KernelManager.transport = "ipc"
    config.KernelManager.ip = str(sockets / "ipc")
    target = out_dir / f"{name}.ipynb"
    client = NotebookClient(notebook, config=config, kernel_name=kernel_name, timeout=timeout,
                            startup_timeout=startup_timeout, allow_errors=False,
                            resources={"metadata": {"path": str(out_dir)}})
    try:
        client.execute(env=kernel_env())
    finally:
        nbformat.write(notebook, target)
        shutil.rmtree(sockets, ignore_errors=True)
    return target


# ---------------------------------------------------------------------- the summary
_HIGHLIGHTS = (  # (label, path in the config tree)
    ("algorithm", "run.algorithm"), ("seed", "run.seed"), ("population", "population.size"),
    ("interaction", "population.interaction"), ("worlds per worker", "population.worlds_per_worker"),
    ("rollout workers", "population.num_rollout_workers"), ("K (episodes per generation)",
                                                            "evolution.interval_episodes"),
    ("eta", "evolution.eta"), ("evolution", "evolution.enabled"), ("lr", "a2c.lr"), ("gamma", "a2c.gamma"),
    ("n_steps", "a2c.n_steps"), ("view radius", "env.observation.view_radius"),
    ("trajectory channel", "env.observation.trajectory"), ("guidance", "env.guidance.enabled"),
    ("guidance mode", "env.guidance.mode"), ("reward preset", "env.reward.preset"),
    ("max generations", "run.max_generations"), ("max wall time (s)", "run.max_wall_time_s"),
)


def _get(tree: Mapping[str, Any] | None, dotted: str) -> Any:
    node: Any = tree or {}
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def _stages(config: Mapping[str, Any] | None) -> str:
    base = _get(config, "env.world") or {}
    parts = []
    for stage in _get(config, "curriculum") or []:
        world = {**base, **(stage.get("world") or {})}
        bits = [f"map {world.get('map')}", f"{world.get('num_agents')} agents", f"{world.get('num_dynamic')} dynamic",
                f"goal range {world.get('goal_range')}"]
        if stage.get("generations"):
            bits.append(f"{stage['generations']} generations")
        if stage.get("success_threshold") is not None:
            bits.append(f"until success {stage['success_threshold']}")
        parts.append(f"{stage.get('name')}: " + ", ".join(bits))
    return "; ".join(parts) or "-"


def _when(value: Any) -> str:
    if value is None or (not isinstance(value, str) and pd.isna(value)):
        return "-"
    return pd.Timestamp(value).strftime("%Y-%m-%d %H:%M:%S %Z").strip()


def manifest_section(run: RunInfo) -> list[str]:
    if run.manifest is None:
        return ["No `run` manifest (the run's configuration is unknown)."]
    m, config = run.manifest, run.config
    start, end = m.get("start_time"), m.get("end_time")
    duration = "-"
    if start is not None and end is not None and not pd.isna(start) and not pd.isna(end):
        duration = f"{(pd.Timestamp(end) - pd.Timestamp(start)).total_seconds():.1f} s"
    try:
        versions = json.loads(m.get("package_versions_json") or "{}")
    except ValueError:
        versions = {}
    rows = [("method", run.label), ("status", m.get("status")), ("start", _when(start)), ("end", _when(end)),
            ("duration", duration), ("git revision", m.get("git_revision") or "-"),
            ("curriculum", _stages(config))]
    rows += [(label, _get(config, path)) for label, path in _HIGHLIGHTS if _get(config, path) is not None]
    shown = ", ".join(f"{k} {v}" for k, v in versions.items() if k in ("mapper-pbt", "torch", "ray", "numpy", "numba"))
    rows.append(("versions", shown or "-"))
    return [markdown_table(pd.DataFrame(rows, columns=["field", "value"]).astype({"value": str}))]


def _every(table: pd.DataFrame, limit: int) -> tuple[pd.DataFrame, str]:
    if len(table) <= limit:
        return table, ""
    step = math.ceil(len(table) / limit)
    keep = sorted(set(range(0, len(table), step)) | {len(table) - 1})
    return table.iloc[keep], f" (every {step}th generation of {len(table)}, and the last)"


def training_section(run: RunInfo, out_dir: Path, max_rows: int = 60) -> list[str]:
    lines = []
    episodes = results.read(run.path, "episodes") if "episodes" in run.tables else results.empty_frame("episodes")
    selection = results.read(run.path, "selection") if "selection" in run.tables else results.empty_frame("selection")
    if len(episodes):
        table = generation_table(episodes, selection)
        csv = out_dir / f"generations_{slug(run.run_id)}.csv"
        table.to_csv(csv, index=False)
        shown, how = _every(table, max_rows)
        lines += [f"### Generations{how}", "",
                  "Success and return per member are the means over its episodes of the generation; best / mean "
                  f"are over members. Full table: [{csv.name}]({csv.name}).", "",
                  markdown_table(shown), ""]
    else:
        lines += ["### Generations", "", "No `episodes` table.", ""]
    if len(selection):
        last = int(selection["generation"].max())
        final = selection[selection["generation"] == last]
        cols = ["member_id", "accumulated_return", "normalized_return", "p_replace", "draw", "replaced",
                "source_member_id", "best_member_id"]
        replaced, total = int(selection["replaced"].sum()), len(selection)
        lines += [f"### Final selection (generation {last})", "",
                  f"Best member {int(final['best_member_id'].iloc[0])}; {int(final['replaced'].sum())} of "
                  f"{len(final)} members replaced. Over the run: {replaced} replacements in {total} member-"
                  f"generations ({selection['generation'].nunique()} selections), mean p_replace "
                  f"{selection['p_replace'].mean():.3f}.", "",
                  markdown_table(final[cols]), ""]
    else:
        lines += ["### Selection", "", "No `selection` table (a run without evolution, e.g. PRIMAL*'s A3C).", ""]
    return lines


def eval_section(run: RunInfo) -> list[str]:
    frame = results.read(run.path, "eval")
    summary = eval_summary(frame)
    lines = []
    for suite, rows in summary.groupby("suite", sort=False):
        order = list(dict.fromkeys(rows["setting"]))
        # a learned policy's sampled and greedy rows are two methods here, never averaged together
        rows = rows.assign(method=method_columns(rows))
        success = rows.pivot_table(index="method", columns="setting", values="success_rate", aggfunc="mean")
        success = success.reindex(columns=order)
        collisions = rows.pivot_table(index="method", columns="setting", values="collision_rate", aggfunc="mean")
        collisions = collisions.reindex(columns=order)
        failed = int(rows["failed"].sum())
        lines += [f"### Suite `{suite}`: mean success rate (method x setting)", "",
                  markdown_table(success, index=True), "", "Mean collision rate:", "",
                  markdown_table(collisions, index=True), "",
                  f"{int(rows['episodes'].sum())} episodes, {failed} failed. Per-setting details:", "",
                  markdown_table(rows.drop(columns=["suite"])), ""]
    if len(failed_rows := frame[frame["status"] != "ok"]):
        lines += [f"First failure: `{failed_rows['error'].iloc[0]}`", ""]
    return lines


#: Worst episodes listed per (suite, setting, method, acting).
WORST_EPISODES = 3


def worst_episodes(frame: pd.DataFrame, count: int = WORST_EPISODES) -> pd.DataFrame:
    """The ``count`` worst ok episodes of each (suite, setting, method, acting): lowest success first, then most
    collisions (all kinds), then the longest; in the suite's setting order."""
    ok = frame[frame["status"] == "ok"].copy()
    if not len(ok):
        return ok
    ok["acting"] = acting_key(ok)
    ok["collisions"] = ok["collisions_static"] + ok["collisions_agent"] + ok["collisions_dynamic"]
    order = {name: i for i, name in enumerate(dict.fromkeys(ok["setting"]))}
    ok = ok.assign(_order=ok["setting"].map(order)).sort_values(
        ["suite", "_order", "method", "acting", "success_rate", "collisions", "steps", "episode"],
        ascending=[True, True, True, True, True, False, False, True], kind="stable")
    return ok.groupby(["suite", "setting", "method", "acting"], sort=False).head(count).drop(columns="_order")


def wait_maps(run_path: Any, worst: pd.DataFrame, out_dir: Path, per_method: int = 1,
              say: Any = None) -> tuple[list[Path], list[str]]:
    """Replay the ``per_method`` worst episodes of each (setting, method) (``render --from-eval``'s exact
    replay: the eval rows hold no per-cell data) and draw, per (suite, setting), one heat map panel per method
    of the agent-steps waited in each cell; returns the PNGs and a note per episode that could not be
    replayed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from .errors import MapperError
    from .evaluation.replay import replay_row

    pngs, notes = [], []
    for (suite, setting), rows in worst.groupby(["suite", "setting"], sort=False):
        panels = []
        for (method, acting), group in rows.groupby(["method", "acting"], sort=False):
            label = method_columns(group.head(1))[0]
            heat, obstacles, episodes = None, None, []
            for row in group.head(per_method).to_dict("records"):
                started = time.perf_counter()
                try:
                    replayed = replay_row(str(run_path), str(setting), int(row["episode"]), str(method),
                                          greedy=True if acting == "greedy" else None)
                except MapperError as error:
                    notes.append(f"suite {suite!r}, setting {setting!r}, {label}, episode "
                                 f"{int(row['episode'])}: not replayed ({error})")
                    continue
                trajectory = replayed.played.trajectory
                heat = trajectory.wait_map() if heat is None else heat + trajectory.wait_map()
                obstacles = trajectory.obstacles
                episodes.append(int(row["episode"]))
                if say is not None:
                    say(f"wait map: {setting}, {label}, episode {int(row['episode'])} "
                        f"replayed in {time.perf_counter() - started:.1f} s")
            if heat is not None:
                panels.append((label, episodes, heat, obstacles))
        if not panels:
            continue
        columns = min(len(panels), 3)
        lines = math.ceil(len(panels) / columns)
        figure, axes = plt.subplots(lines, columns, figsize=(4.2 * columns, 4.0 * lines), squeeze=False)
        for ax in axes.flat[len(panels):]:
            ax.axis("off")
        for ax, (label, episodes, heat, obstacles) in zip(axes.flat, panels, strict=False):
            shown = np.ma.masked_where(obstacles | (heat == 0), heat)
            ax.imshow(obstacles, cmap="Greys", vmin=0, vmax=2.5, interpolation="nearest")
            image = ax.imshow(shown, cmap="inferno_r", interpolation="nearest")
            row, col = np.unravel_index(int(np.argmax(heat)), heat.shape)
            ax.set_title(f"{label}, episode {', '.join(map(str, episodes))}\nmost: {int(heat.max())} at (x {col}, "
                         f"y {row})", fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
            figure.colorbar(image, ax=ax, fraction=0.046, pad=0.02, label="agent-steps waited")
        figure.suptitle(f"{suite} / {setting}: where agents waited in the worst episode of each method", fontsize=10)
        figure.tight_layout()
        png = out_dir / f"waits_{slug(str(suite))}_{slug(str(setting))}.png"
        figure.savefig(png, dpi=90)
        plt.close(figure)
        pngs.append(png)
    return pngs, notes


def worst_section(run: RunInfo, out_dir: Path, link: Any, replays: int = 1, say: Any = None) -> list[str]:
    """The worst episodes of every (suite, setting, method) with the command that replays each, and the wait
    heat maps of the worst ones (:func:`wait_maps`, ``replays`` per method; 0: none)."""
    worst = worst_episodes(results.read(run.path, "eval"))
    if not len(worst):
        return []
    shown = worst.assign(method=method_columns(worst),
                         replay=[f"`{replay_command(str(run.path), row)}`" for row in worst.to_dict("records")])
    columns = ["suite", "setting", "method", "episode", "success_rate", "collisions_static", "collisions_agent",
               "collisions_dynamic", "steps", "replay"]
    lines = ["### Worst episodes", "",
             f"The {WORST_EPISODES} worst episodes of each setting and method (lowest success, then most collisions); "
             "each command writes the replay page of that episode (`render --from-eval` plays it again with the "
             "row's seeds, acting and weights, and refuses if its metrics differ from the row's).", "",
             markdown_table(shown[columns]), ""]
    if replays > 0:
        pngs, notes = wait_maps(run.path, worst, out_dir, replays, say)
        lines += ["### Where agents waited", "",
                  "Agent-steps waited per cell (not yet arrived and not moving: by choice or blocked) in the "
                  f"{replays} worst episode(s) of each method, per setting. The eval rows hold no per-cell data, so "
                  "these episodes were replayed (exactly, as `render --from-eval`) to draw them.", ""]
        lines += [f"![{png.stem}]({link(png)})" for png in pngs] + [""]
        lines += [f"- {note}" for note in notes] + ([""] if notes else [])
    return lines


def write_summary(root: Path, runs: Sequence[RunInfo], jobs: Sequence[NotebookJob], out_dir: Path,
                  markdown: Path | None = None, replays: int = 1, say: Any = None) -> Path:
    """``out_dir/summary.md``, or ``markdown`` (links then lead from its directory to ``out_dir``)."""
    path = Path(markdown) if markdown is not None else out_dir / "summary.md"
    path.parent.mkdir(parents=True, exist_ok=True)

    def link(target: Path) -> str:
        return Path(os.path.relpath(target, path.parent.resolve())).as_posix()

    lines = [f"# Report: `{root}`", "",
             f"Written {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M:%S} UTC by `mapper-pbt report`; "
             f"{len(runs)} results director{'y' if len(runs) == 1 else 'ies'}: "
             + ", ".join(f"`{r.run_id}` ({r.label if r.is_training else 'eval'})" for r in runs) + ".", ""]
    lines += ["## Figures", ""]
    for job in jobs:
        status = "" if job.status == "ok" else f" -- **{job.status}**: {job.error}"
        lines.append(f"- [{job.name}.ipynb]({link(out_dir / f'{job.name}.ipynb')}) ({job.why}; "
                     f"{job.seconds:.1f} s){status}")
        for output in job.outputs:
            lines.append(f"  - [{output.name}]({link(output)})")
    if not jobs:
        lines.append("No notebook applies to these tables.")
    lines.append("")
    for job in jobs:
        for output in job.outputs:
            if output.suffix.lower() in (".png", ".gif"):
                lines += [f"![{output.stem}]({link(output)})", ""]
    for run in runs:
        if not run.is_training and run.manifest is None:
            continue
        lines += [f"## Run `{run.run_id}` ({run.label})", "", f"Directory: `{run.path}`", "", "### Manifest", ""]
        lines += manifest_section(run) + [""]
        if run.is_training:
            lines += training_section(run, out_dir)
    for run in runs:
        if "eval" in run.tables:
            lines += [f"## Evaluation `{run.run_id}`", "", f"Directory: `{run.path}`", ""]
            lines += eval_section(run)
            lines += worst_section(run, out_dir, link, replays, say)
    if (out_dir / "table1.md").is_file():
        lines += ["## Table I beside the paper", "", (out_dir / "table1.md").read_text().strip(), ""]
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path


def _outputs_of(name: str, out_dir: Path, before: Mapping[Path, float]) -> list[Path]:
    found = []
    for path in sorted(out_dir.iterdir()):
        if path.is_file() and path.name.startswith(name) and path.suffix.lower() in (".png", ".gif", ".csv", ".md"):
            if path not in before or path.stat().st_mtime > before[path]:
                found.append(path)
    return found


def _one_line(error: BaseException) -> str:
    text = str(error).strip()
    # nbclient's CellExecutionError ends with the exception line; keep that.
    lines = [line for line in text.splitlines() if line.strip()]
    last = next((line for line in reversed(lines) if re.match(r"^\w*(Error|Exception)\b", line)),
                lines[-1] if lines else type(error).__name__)
    return re.sub(r"\x1b\[[0-9;]*m", "", last)[:300]


def make_report(run_dir: str | os.PathLike[str], out: str | os.PathLike[str] | None = None,
                timeout: int = CELL_TIMEOUT_S, only: Iterable[str] | None = None, quiet: bool = False,
                markdown: str | os.PathLike[str] | None = None, wait_maps: int = 0) -> tuple[Path, list[NotebookJob]]:
    """Run the applicable notebooks on ``run_dir`` and write ``summary.md``; returns its path and the jobs."""
    root = location(run_dir)
    runs = find_runs(root)
    # A run on object storage gets its report on local disk: ./report/<run id> unless --output says where.
    out_dir = Path(out) if out else (root / "report" if isinstance(root, Path) else Path("report") / root.name)
    out_dir.mkdir(parents=True, exist_ok=True)
    out_dir = out_dir.resolve()
    jobs = plan_notebooks(runs, out_dir)
    if only is not None:
        wanted = set(only)
        jobs = [j for j in jobs if j.name in wanted]
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    for job in jobs:
        before = {p: p.stat().st_mtime for p in out_dir.iterdir() if p.is_file()}
        started = time.perf_counter()
        try:
            execute_notebook(job.name, job.parameters, out_dir, timeout=timeout)
            job.status = "ok"
        except ReportError:
            raise
        except Exception as error:  # a failing cell: recorded, the other notebooks still run
            job.status, job.error = "failed", _one_line(error)
        job.seconds = time.perf_counter() - started
        job.outputs = _outputs_of(job.name, out_dir, before)
        say(f"{job.name}: {job.status} in {job.seconds:.1f} s ({len(job.outputs)} files)"
            + (f": {job.error}" if job.error else ""))
    summary = write_summary(root, runs, jobs, out_dir, None if markdown is None else Path(markdown), wait_maps, say)
    say(f"wrote {summary}")
    return summary, jobs

