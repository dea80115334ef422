"""The package's own description and its public entry points name things that exist after the move to
one folder per layer."""

import importlib
import importlib.util
import re

import mapper_pbt


def test_the_package_docstring_names_only_modules_that_exist():
    names = set(re.findall(r"``([a-z_][a-z_.]*)``", mapper_pbt.__doc__ or ""))
    modules = {n.split(".read")[0] for n in names}
    assert {"world", "learning", "population", "population.remote", "results", "config"} <= modules
    missing = sorted(n for n in modules if importlib.util.find_spec(f"mapper_pbt.{n}") is None)
    assert not missing, f"mapper_pbt's docstring names modules that do not exist: {missing}"


def test_the_public_entry_points_users_write_still_resolve():
    from mapper_pbt import load_policy, results
    from mapper_pbt.env import parallel_env
    from mapper_pbt.world import BatchedWorld

    assert results.read is importlib.import_module("mapper_pbt.results.tables").read
    assert parallel_env is importlib.import_module("mapper_pbt.world.env").parallel_env
    assert BatchedWorld is importlib.import_module("mapper_pbt.world.batched").BatchedWorld
    assert load_policy is importlib.import_module("mapper_pbt.learning.policies").load_policy


def test_every_results_path_option_is_output_and_the_old_out_still_parses():
    from mapper_pbt.cli import build_parser

    parser = build_parser()
    assert parser.parse_args(["render", "--output", "a.gif"]).output == "a.gif"
    assert parser.parse_args(["render", "--out", "a.svg"]).output == "a.svg"
    assert parser.parse_args(["report", "runs", "--output", "rep"]).output == "rep"
    assert parser.parse_args(["report", "runs", "--out", "rep"]).output == "rep"
    assert parser.parse_args(["train", "jobs/smoke.yaml", "--output", "r"]).output == "r"
