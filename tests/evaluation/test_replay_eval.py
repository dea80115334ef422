"""``mapper-pbt render --from-eval``: an eval row replayed exactly, or refused in one line.

The rows are table1_small's, written by eval's own code (``suite.plan`` + ``run_chunk``, as a worker plays
them) for LRA* and the shipped ``mapper`` policy on the suite's two smallest settings (a few seconds).
"""

from __future__ import annotations

import shutil

import pandas as pd
import pytest

from mapper_pbt import cli
from mapper_pbt.browser import chromium, console_errors, open_page
from mapper_pbt.evaluation.replay import replay_command
from mapper_pbt.evaluation.suite import load_suite, parse_method, plan, run_chunk
from mapper_pbt.results import tables

SETTINGS = ("20x20_a15_d10", "20x20_a35_d30")


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    suite = load_suite("jobs/eval/table1_small.yaml")
    suite = suite.model_copy(update={"settings": tuple(s for s in suite.settings if s.name in SETTINGS)})
    run_dir = tmp_path_factory.mktemp("eval") / "small"
    the_plan = plan(suite, [parse_method("lra_star"), parse_method("mapper")], "small")
    with tables.ResultWriter(run_dir, "small", "eval") as writer:
        for chunk in the_plan.chunks:
            writer.append("eval", run_chunk(chunk)["rows"])
    return run_dir


def render(*args: str) -> int:
    return cli.main(["render", *args])


@pytest.mark.parametrize("method", ["lra_star", "mapper"])
@pytest.mark.parametrize("setting", SETTINGS)
def test_every_row_replays_with_its_recorded_metrics(rows, tmp_path, capsys, method, setting):
    page = tmp_path / "episode.html"
    assert render("--from-eval", str(rows), "--setting", setting, "--episode", "0", "--method", method,
                  "--output", str(page)) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "replayed with its recorded metrics" in out and page.is_file()


def test_the_replayed_page_plays_the_rows_episode(rows, tmp_path, capsys):
    page = tmp_path / "mapper.html"
    assert render("--from-eval", str(rows), "--setting", SETTINGS[1], "--episode", "0", "--method", "mapper",
                  "--output", str(page)) == 0
    row = tables.read(rows, "eval").query("method == 'mapper' and setting == @SETTINGS[1]").iloc[0]
    with chromium() as driver:
        open_page(driver, page)
        assert console_errors(driver) == []
        steps, success = driver.execute_script(
            "const d = JSON.parse(document.getElementById('replay-data').textContent);"
            "return [window.replay.numSteps, d.success[d.steps]]")
    assert steps == row["steps"] and success == pytest.approx(row["success_rate"], abs=1e-6)


def test_a_row_whose_metrics_differ_is_refused_in_one_line(rows, tmp_path, capsys):
    changed = tmp_path / "changed"
    frame = tables.read(rows, "eval")
    frame.loc[(frame["method"] == "lra_star") & (frame["setting"] == SETTINGS[0]), "collisions_dynamic"] += 1
    records = [{k: (None if pd.isna(v) else v) for k, v in r.items()} for r in frame.astype(object).to_dict("records")]
    with tables.ResultWriter(changed, "small", "eval") as writer:
        writer.append("eval", records)
    page = tmp_path / "refused.html"
    assert render("--from-eval", str(changed), "--setting", SETTINGS[0], "--episode", "0", "--method", "lra_star",
                  "--output", str(page)) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --from-eval: the replay of method 'lra_star'") and "\n" not in err
    assert "collisions_dynamic" in err and "Traceback" not in err and not page.exists()


@pytest.mark.parametrize(("args", "expected"), [
    (["--setting", "nowhere", "--episode", "0"], "error: --setting 'nowhere': no rows of that setting"),
    (["--setting", SETTINGS[0], "--episode", "7", "--method", "mapper"], "error: --episode 7: method 'mapper' has no "
                                                                         "row of episode 7"),
    (["--setting", SETTINGS[0], "--episode", "0", "--method", "primal-star"], "error: --method 'primal-star': setting"),
    (["--setting", SETTINGS[0], "--episode", "0"], "error: --method: setting '20x20_a15_d10' has rows of 2 methods"),
    (["--setting", SETTINGS[0], "--episode", "0", "--method", "mapper", "--greedy"],
     "error: --greedy: method 'mapper' has no greedy rows"),
    (["--setting", SETTINGS[0], "--episode", "0", "--method", "mapper", "--output", "x.png"],
     "error: --output 'x.png': expected a file name ending in .gif, .svg, .html"),
    (["--episode", "0"], "error: --setting: missing"),
])
def test_bad_input_is_one_line_naming_the_field(rows, capsys, args, expected):
    assert render("--from-eval", str(rows), *args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(expected) and "\n" not in err, err


def test_a_suite_file_that_changed_is_refused(rows, tmp_path, capsys):
    suite = tmp_path / "table1_small.yaml"
    shutil.copy("jobs/eval/table1_small.yaml", suite)
    suite.write_text(suite.read_text().replace("seed: 0 ", "seed: 1 "))
    assert render("--from-eval", str(rows), "--setting", SETTINGS[0], "--episode", "0", "--method", "lra_star",
                  "--suite", str(suite), "--output", str(tmp_path / "x.html")) == 2
    err = capsys.readouterr().err.strip()
    assert "the row was played as" in err and "expected the suite file the evaluation ran" in err


def test_the_report_command_line_replays_the_row(rows, tmp_path, capsys, monkeypatch):
    row = tables.read(rows, "eval").query("method == 'lra_star'").iloc[0].to_dict()
    command = replay_command(str(rows), row, output=str(tmp_path / "again.html"))
    words = command.split()
    assert words[:2] == ["mapper-pbt", "render"]
    assert cli.main(words[1:]) == 0 and (tmp_path / "again.html").is_file()


def test_the_report_lists_the_worst_episodes_and_draws_where_agents_waited(rows, tmp_path):
    from mapper_pbt.analysis.frames import find_runs
    from mapper_pbt.report import worst_section

    (run,) = find_runs(rows)
    text = "\n".join(worst_section(run, tmp_path, lambda path: path.name, replays=1))
    assert text.count("| table1_small |") == 4 and text.count("`mapper-pbt render --from-eval ") == 4
    assert "replayed" in text and "not replayed" not in text
    assert sorted(p.name for p in tmp_path.glob("waits_*.png")) == [f"waits_table1_small_{s}.png" for s in SETTINGS]
    assert "![waits_table1_small_20x20_a35_d30](waits_table1_small_20x20_a35_d30.png)" in text


def test_the_worst_episodes_are_the_lowest_success_then_the_most_collisions():
    from mapper_pbt.report import worst_episodes

    base = {"suite": "s", "setting": "a", "method": "m", "acting": None, "status": "ok", "collisions_static": 0,
            "collisions_agent": 0, "steps": 10}
    frame = pd.DataFrame([{**base, "episode": e, "success_rate": s, "collisions_dynamic": c}
                          for e, s, c in [(0, 1.0, 9), (1, 0.5, 1), (2, 0.5, 4), (3, 0.9, 0), (4, 1.0, 0)]])
    assert worst_episodes(frame, 3)["episode"].tolist() == [2, 1, 3]
