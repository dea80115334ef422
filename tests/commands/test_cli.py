"""The real command line, end to end (subprocesses), for the world-side commands."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from PIL import Image

pytestmark = pytest.mark.subprocess  # and, for `train`, Ray (test-fast leaves the whole module out)


def cli(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, "-m", "mapper_pbt.cli", *args], capture_output=True, text=True,
                         timeout=300)
    if check:
        assert out.returncode == 0, out.stderr
    return out


def test_bench_env_prints_figures_and_a_json_last_line():
    out = cli("bench", "env", "--map", "20_20", "--agents", "4", "--dynamic", "4", "--seconds", "0.5", "--json")
    assert "agent-steps/s" in out.stdout
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["agent_steps_per_s"] > 0 and result["agents"] == 4
    assert set(result["time_share"]) >= {"dynamic", "move", "observation"}


@pytest.mark.parametrize("before", ["nchw", "full-forward"])
def test_bench_eval_times_the_shipped_policy_both_ways_on_the_same_episodes(before):
    out = cli("bench", "eval", "--method", "mapper", "--map", "20_20", "--agents", "6", "--dynamic", "2",
              "--goal-range", "6", "--episodes", "1", "--repeats", "1", "--before", before, "--json")
    assert "ratio default / before" in out.stdout
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["against"] == before
    # The slower paths play the same episodes (NCHW's logits differ from channels_last's by about 1e-7: an
    # action flips only if a draw falls that close to a boundary, which these few steps do not meet).
    assert result["same_episodes"] is True and result["success_rate"] > 0  # agents reach goals and rest
    assert result["default"]["median"] > 0 and result["before"]["median"] > 0


def test_bench_eval_refuses_a_bad_count_in_one_line(capsys):
    from mapper_pbt import cli as command

    assert command.main(["bench", "eval", "--episodes", "0"]) == 2
    assert capsys.readouterr().err.strip() == "error: --episodes 0: expected an integer >= 1"
    assert command.main(["bench", "eval", "--before", "gpu"]) == 2
    assert capsys.readouterr().err.strip() == "error: --before 'gpu': expected one of ['full-forward', 'nchw']"


def test_render_writes_an_animated_gif_people_can_read(tmp_path):
    path = tmp_path / "episode.gif"
    out = cli("render", "--output", str(path), "--map", "20_20", "--agents", "3", "--dynamic", "2", "--steps", "6")
    assert "wrote" in out.stdout
    with Image.open(path) as gif:
        # 24-pixel cells on a 20x20 map (render.auto_cell_px: not a 160-pixel thumbnail), and under the map a
        # step counter and the legend
        assert gif.size[0] == 20 * 24 and gif.size[1] > 20 * 24 + 16 and gif.n_frames >= 2
    out = cli("render", "--output", str(tmp_path / "small.gif"), "--map", "20_20", "--agents", "3", "--dynamic", "2",
              "--steps", "2", "--cell-px", "8")
    with Image.open(tmp_path / "small.gif") as gif:
        assert gif.size[0] == 160


def test_bad_input_is_one_clear_line_and_exit_status_2(tmp_path):
    out = cli("render", "--output", str(tmp_path / "x.gif"), "--map", "atlantis", check=False)
    assert out.returncode == 2
    assert out.stderr.startswith("error: ") and "atlantis" in out.stderr and "Traceback" not in out.stderr
    out = cli("render", "--output", str(tmp_path / "x.gif"), "--set", "env.world.num_agents=-3", check=False)
    assert out.returncode == 2 and "num_agents" in out.stderr and "Traceback" not in out.stderr


def test_maps_lists_the_bundled_maps():
    out = cli("maps")
    assert "120_130" in out.stdout and "60_65_hard" in out.stdout


SMOKE = "jobs/smoke.yaml"


def assert_one_line_error(out: subprocess.CompletedProcess, *words: str) -> None:
    assert out.returncode == 2, out.stdout + out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), out.stderr
    assert "Traceback" not in out.stderr
    for word in words:
        assert word in lines[0], (word, lines[0])


def test_a_reader_that_goes_away_ends_the_command_quietly_with_the_sigpipe_status():
    # `mapper-pbt maps list | head -1`: here the reader is gone before the command prints anything (it closes
    # the pipe at once; the command takes a moment to import), which is when Python traced back at its last flush.
    process = subprocess.Popen([sys.executable, "-m", "mapper_pbt.cli", "maps", "list"], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    process.stdout.close()
    stderr = process.stderr.read()
    assert process.wait(timeout=120) == 141, stderr
    assert stderr == ""


def test_bad_train_config_files_and_values_are_one_line_errors(tmp_path):
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)))
    assert_one_line_error(cli("train", str(binary), check=False), "binary.yaml", "not UTF-8")
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert_one_line_error(cli("train", str(empty), check=False), "empty.yaml", "empty")
    # Every field's case is in test_config.py; here, that the command turns them into one line.
    for override, field in [("env.world.time_limit=1.0e+20", "time_limit"), ("env.reward.move=.nan", "move")]:
        out = cli("train", SMOKE, "--set", override, "--output", str(tmp_path / "out"), check=False)
        assert_one_line_error(out, field)
    assert not (tmp_path / "out").exists()


def test_an_unwritable_output_is_one_line_error_before_ray_starts(tmp_path):
    regular = tmp_path / "a-file"
    regular.write_text("x")
    cases = [(str(regular), "Not a directory"), ("/proc/mapper-pbt", "")]
    from faults import tmpfs

    with tmpfs("1m", read_only=True) as read_only:
        cases.append((str(read_only), "Read-only file system"))
        immutable = tmp_path / "immutable"
        immutable.mkdir()
        subprocess.run(["chattr", "+i", str(immutable)], check=True)
        try:
            cases.append((str(immutable), "Operation not permitted"))
            for output, cause in cases:
                out = cli("train", SMOKE, "--output", output, "--run-id", "r", check=False)
                assert_one_line_error(out, f"cannot write '{output}", cause)
                assert "ray" not in out.stdout.lower()  # nothing started
        finally:
            subprocess.run(["chattr", "-i", str(immutable)], check=True)
