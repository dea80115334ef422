"""The analysis notebooks and `mapper-pbt report`, on small real results.

One session fixture takes the smoke run that the Ray tests share (conftest.smoke_run: `mapper-pbt train
jobs/smoke.yaml`, cut down to 16-step episodes), evaluates LRA*, the random controller and the smoke checkpoint
on a tiny suite (`mapper-pbt eval`), adds a synthetic second method (an ablation's config, rows written with
results.ResultWriter) so the learning curves group two methods, and runs `mapper-pbt report` once on the
directory holding all three; the tests read what it wrote.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import nbformat
import pytest
from PIL import Image
from runs import synthetic_run

from mapper_pbt import report
from mapper_pbt.analysis import frames
from mapper_pbt.cli import main as cli_main
from mapper_pbt.config import load_config
from mapper_pbt.results import tables as results

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = ("learning_curves", "lineage", "table1", "goal_range", "replay")
PAPER_NUMBERS = ("0.971", "0.877", "0.964", "0.996", "0.961", "0.836", "0.980", "0.999", "0.854", "0.607",
                 "0.971", "0.997", "0.256", "0.516", "0.352", "0.473", "0.221", "0.404", "0.992", "0.324",
                 "0.211", "0.389", "0.994")

TINY_SUITE = """\
name: tiny
seed: 0
episodes_per_chunk: 2
settings:   # one setting of the paper's Table I (short episodes), and a two-point goal-range sweep
  - {name: 20x20_a15_d10, map: "20_20", num_agents: 15, num_dynamic: 10, goal_range: null, episodes: 2,
     time_limit: 32}
  - {name: 20x20_a4_d2_gr3, map: "20_20", num_agents: 4, num_dynamic: 2, goal_range: 3, episodes: 2, time_limit: 24}
  - {name: 20x20_a4_d2_gr6, map: "20_20", num_agents: 4, num_dynamic: 2, goal_range: 6, episodes: 2, time_limit: 24}
"""

def cli(*args: object, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mapper_pbt.cli", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="session")
def produced(tmp_path_factory: pytest.TempPathFactory, smoke_run: SimpleNamespace) -> SimpleNamespace:
    root = tmp_path_factory.mktemp("analysis")
    runs = root / "runs"
    # The smoke run every Ray test reads (conftest.smoke_run; a broken train fails it there, never a skip),
    # copied beside the eval and the synthetic run so that the report finds all three in one directory.
    shutil.copytree(smoke_run.run_dir, runs / "smoke")
    suite = root / "tiny.yaml"
    suite.write_text(TINY_SUITE)
    # The eval command in this process (--workers 0): one interpreter start less than a subprocess.
    code = cli_main(["eval", "--suite", str(suite), "--method", "lra_star", "--method", "random", "--method",
                     f"mapper={runs / 'smoke'}", "--output", str(runs), "--run-id", "ev", "--workers", "0"])
    assert code == 0, "`mapper-pbt eval` failed in the analysis fixture"
    # The same policy greedy, its own run: the tables and Fig. 4 draw it as a second column / curve.
    code = cli_main(["eval", "--suite", str(suite), "--method", f"mapper={runs / 'smoke'}", "--greedy",
                     "--output", str(runs), "--run-id", "ev-greedy", "--workers", "0"])
    assert code == 0, "`mapper-pbt eval --greedy` failed in the analysis fixture"
    synthetic_run(runs / "notraj", "notraj", "jobs/ablation_no_traj.yaml")
    out = root / "report"
    made = cli("report", runs, "--output", out)
    return SimpleNamespace(root=root, runs=runs, out=out, report=made)


def _outputs(path: Path) -> tuple[str, list[dict]]:
    """Every text / markdown output of an executed notebook, joined, and its error outputs."""
    notebook = nbformat.read(path, as_version=4)
    texts, errors = [], []
    for cell in notebook.cells:
        for output in cell.get("outputs", []):
            if output["output_type"] == "error":
                errors.append(output)
            elif output["output_type"] == "stream":
                texts.append(output["text"])
            else:
                data = output.get("data", {})
                texts.extend(str(data[key]) for key in ("text/markdown", "text/plain") if key in data)
    return "\n".join(texts), errors


# ---------------------------------------------------------------------- the report on real results
@pytest.mark.notebook
def test_report_executes_every_notebook_and_saves_the_figures(produced):
    assert produced.report.returncode == 0, produced.report.stderr
    for name in NOTEBOOKS:
        path = produced.out / f"{name}.ipynb"
        assert path.is_file(), f"{name} was not executed: {produced.report.stdout}"
        text, errors = _outputs(path)
        assert not errors, f"{name}: {errors[0]['ename']}: {errors[0]['evalue']}"
        assert "injected-parameters" in json.dumps(nbformat.read(path, as_version=4).cells[1]["metadata"])
    figures = ["learning_curves.png", "learning_curves_members.png", "learning_curves_updates.png",
               "lineage_smoke.png", "lineage_notraj.png", "lineage_p_replace.png", "table1.png",
               "goal_range_tiny.png", "replay_frames.png"]
    for name in figures:
        with Image.open(produced.out / name) as image:
            assert image.format == "PNG" and min(image.size) > 100, name
    with Image.open(produced.out / "replay.gif") as gif:
        assert gif.n_frames >= 2
    curves, _ = _outputs(produced.out / "learning_curves.ipynb")
    assert "MAPPER w/o traj" in curves and "| smoke | MAPPER |" in curves  # grouped by the runs' configs
    replay, _ = _outputs(produced.out / "replay.ipynb")
    assert "checkpoint" in replay and "smoke" in replay
    sweep, _ = _outputs(produced.out / "goal_range.ipynb")
    assert "mapper (sampled)" in sweep and "mapper (greedy)" in sweep  # one curve per acting
    assert "mapper (greedy)" in (produced.out / "table1.md").read_text()


@pytest.mark.notebook
def test_summary_has_the_manifest_the_generations_table_and_figure_links(produced):
    summary = (produced.out / "summary.md").read_text()
    assert "## Run `smoke` (MAPPER)" in summary and "## Run `notraj` (MAPPER w/o traj)" in summary
    assert "| git revision |" in summary and "| K (episodes per generation) | 2 |" in summary
    assert "| generation | stage | episodes | best_success | mean_success | mean_return |" in summary
    smoke = summary.split("## Run `smoke`")[1]
    assert "| 0 | smoke | 4 |" in smoke and "| 1 | smoke | 4 |" in smoke  # 2 members x K = 2 episodes
    assert "### Final selection (generation 1)" in smoke
    assert "### Suite `tiny`: mean success rate (method x setting)" in summary
    for name in ("learning_curves.png", "lineage_smoke.png", "table1.png", "goal_range_tiny.png", "replay.gif"):
        assert f"]({name})" in summary
        assert f"![{Path(name).stem}]({name})" in summary
    assert "**failed**" not in summary
    generations = (produced.out / "generations_smoke.csv").read_text().splitlines()
    assert len(generations) == 3 and generations[0].startswith("generation,stage,episodes,best_success")


@pytest.mark.notebook
def test_table1_output_has_the_papers_numbers_beside_ours(produced):
    text, _ = _outputs(produced.out / "table1.ipynb")
    for number in PAPER_NUMBERS:
        assert number in text, number
    assert "Liu" in text and "Table I" in text
    for column in frames.PAPER_METHODS:
        assert column in text
    table = (produced.out / "table1.md").read_text()
    row = next(line for line in table.splitlines() if "20x20_a15_d10" in line)
    assert "0.996" in row and "1.000" in row  # the paper's LRA* and MAPPER numbers beside ours
    header = table.splitlines()[2]
    assert "LRA* [lra_star] (ours)" in header and "LRA* (paper)" in header and "random (ours)" in header


# ---------------------------------------------------------------------- errors and missing tables
@pytest.mark.subprocess
def test_a_missing_run_dir_is_exit_status_2_and_one_line(tmp_path):
    out = cli("report", tmp_path / "nowhere", timeout=60)
    assert out.returncode == 2
    assert out.stderr.startswith("error: run directory") and "does not exist" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    (tmp_path / "empty").mkdir()
    out = cli("report", tmp_path / "empty", timeout=60)
    assert out.returncode == 2 and "no results tables" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


@pytest.mark.notebook
def test_notebooks_say_so_when_their_table_is_missing(produced, tmp_path):
    eval_only, training_only = produced.runs / "ev", produced.runs / "notraj"
    cases = {"learning_curves": ({"RUN_DIRS": [str(eval_only)]}, "No `episodes` table"),
             "lineage": ({"RUN_DIRS": [str(eval_only)]}, "No `selection` table"),
             "table1": ({"EVAL_DIRS": [str(training_only)]}, "No `eval` table"),
             "goal_range": ({"EVAL_DIRS": [str(training_only)]}, "No `eval` table")}
    for name, (parameters, expected) in cases.items():
        out = tmp_path / name
        path = report.execute_notebook(name, {**parameters, "OUT_DIR": str(out)}, out)
        text, errors = _outputs(path)
        assert not errors and expected in text, name
    # A run directory without a checkpoint: the replay says so and plays the random controller.
    out = tmp_path / "replay"
    path = report.execute_notebook("replay", {"POLICY": str(training_only), "MAP": "20_20", "AGENTS": 3,
                                              "DYNAMIC": 2, "MAX_STEPS": 6, "OUT_DIR": str(out)}, out)
    text, errors = _outputs(path)
    assert not errors and "No checkpoint" in text and "Policy **random**" in text
    assert (out / "replay.gif").is_file() and (out / "replay_frames.png").is_file()


@pytest.mark.notebook
def test_report_defaults_to_run_dir_report_and_skips_what_does_not_apply(produced):
    summary, jobs = report.make_report(produced.runs / "ev", only=(), quiet=True)
    assert summary == (produced.runs / "ev" / "report" / "summary.md").resolve() and jobs == []
    text = summary.read_text()
    assert "## Evaluation `ev`" in text and "## Run" not in text
    planned = {job.name for job in report.plan_notebooks(frames.find_runs(produced.runs / "ev"), Path("x"))}
    assert planned == {"table1", "goal_range"}  # no episodes, selection or checkpoint there
    planned = {job.name for job in report.plan_notebooks(frames.find_runs(produced.runs / "notraj"), Path("x"))}
    assert planned == {"learning_curves", "lineage"}


# ---------------------------------------------------------------------- the helpers the notebooks use
@pytest.mark.parametrize(("config", "label"), [
    ("jobs/smoke.yaml", "MAPPER"), ("jobs/ablation_no_traj.yaml", "MAPPER w/o traj"),
    ("jobs/ablation_no_guid.yaml", "MAPPER w/o guid"), ("jobs/primal_star.yaml", "PRIMAL*"),
    ("jobs/code_stage1.yaml", "MAPPER-code"), ("jobs/code_passages.yaml", "MAPPER-code (masked)")])
def test_method_label_from_a_jobs_config(config, label):
    assert frames.method_label(json.loads(load_config(ROOT / config).model_dump_json())) == label


def test_a_shipped_policys_eval_rows_carry_its_shipped_column_not_its_recipes():
    """mapper-doors is the code's recipe fine-tuned (its config reads 'MAPPER-code (masked)'); its rows, evaluated
    from its shipped folder, are labelled 'MAPPER-doors', as `policy list` names it (and so for mapper-code and
    mapper). The shipped file evaluated under another method name is labelled by its config."""
    from mapper_pbt.learning.policy_dirs import METHODS

    for name in ("mapper-doors", "mapper-code", "mapper"):
        weights = str(ROOT / "policies" / name / "weights.pt")
        assert frames.eval_label(name, weights) == METHODS[name]
    doors = json.loads((ROOT / "policies" / "mapper-doors" / "manifest.json").read_text())["config"]
    assert frames.method_label(doors) == "MAPPER-code (masked)"
    assert frames.eval_label("my-doors", str(ROOT / "policies" / "mapper-doors" / "weights.pt")) \
        == "MAPPER-code (masked)"


def test_a_policy_acting_with_carrot_guidance_or_masked_moves_is_not_the_papers_mapper():
    shipped = json.loads((ROOT / "policies" / "mapper-general" / "manifest.json").read_text())["config"]
    assert frames.method_label(shipped) == "MAPPER-general"
    for override in ("env.guidance.mode=carrot", "model.mask_blocked_moves=true"):
        config = json.loads(load_config(ROOT / "jobs" / "stage2.yaml", [override]).model_dump_json())
        assert frames.method_label(config) == "MAPPER-general", override


def test_generation_table_and_curve_stats(tmp_path):
    synthetic_run(tmp_path / "a", "a", str(ROOT / "jobs/ablation_no_guid.yaml"), generations=2, members=3, k=2)
    episodes, selection = results.read(tmp_path / "a", "episodes"), results.read(tmp_path / "a", "selection")
    table = frames.generation_table(episodes, selection)
    assert list(table["generation"]) == [0, 1] and list(table["episodes"]) == [6, 6]
    member_means = episodes.groupby(["generation", "member_id"])["success_rate"].mean()
    assert table["best_success"].iloc[0] == pytest.approx(member_means[0].max())
    assert table["mean_success"].iloc[1] == pytest.approx(member_means[1].mean())
    assert list(table["replaced"]) == list(selection.groupby("generation")["replaced"].sum())
    runs = frames.runs_of([tmp_path])
    assert [r.label for r in runs] == ["MAPPER w/o guid"]
    stats = frames.curve_stats(frames.member_generations(frames.read_runs(runs, "episodes")), "success_rate")
    assert list(stats["members"]) == [3, 3] and list(stats["runs"]) == [1, 1]
    assert (stats["min"] <= stats["q25"]).all() and (stats["q75"] <= stats["max"]).all()


def test_goal_ranges_from_setting_names_and_paper_matching():
    frame = results.empty_frame("eval").iloc[:0]
    assert frames.setting_goal_ranges(frame) == {}
    import pandas as pd

    frame = pd.DataFrame({"suite": ["s"] * 4, "setting": ["65x65_gr5", "goal_range_20", "range60", "20x20_a15_d10"]})
    assert frames.setting_goal_ranges(frame, search_dirs=[ROOT / "nowhere"]) == {
        ("s", "65x65_gr5"): 5, ("s", "goal_range_20"): 20, ("s", "range60"): 60, ("s", "20x20_a15_d10"): None}
    assert frames.map_size("60_65_hard") == "60x65" and frames.map_size("random") is None
    paper = frames.paper_table1().set_index(["map_size", "num_agents", "num_dynamic"])
    assert paper.loc[("120x130", 150, 40), "PRIMAL*"] == 0.389


def test_injected_parameters_follow_the_parameters_cell():
    notebook = nbformat.read(ROOT / "analysis" / "lineage.ipynb", as_version=4)
    assert "parameters" in notebook.cells[0]["metadata"]["tags"]
    injected = report.inject_parameters(notebook, {"RUN_DIRS": ["/x"], "OUT_DIR": "/y"})
    assert injected.cells[1]["source"].endswith("RUN_DIRS = ['/x']\nOUT_DIR = '/y'\n")
    assert len(injected.cells) == len(notebook.cells) + 1
    again = report.inject_parameters(injected, {"OUT_DIR": "/z"})
    assert len(again.cells) == len(notebook.cells) + 1 and "'/z'" in again.cells[1]["source"]
