"""The package's own description and its public entry points name things that exist after the move to
one folder per layer."""

import ast
import importlib
import importlib.util
import io
import re
import tokenize
from pathlib import Path

import mapper_pbt

ROOT = Path(__file__).resolve().parents[2]
DOTTED = re.compile(r"(?<![\w./])mapper_pbt(?:\.[A-Za-z_][A-Za-z_0-9]*)+")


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


def resolves(name: str) -> bool:
    """``mapper_pbt.<module>.<name>``: the longest prefix that is a module imports and the rest are its attributes."""
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        try:
            spec = importlib.util.find_spec(".".join(parts[:end]))
        except ModuleNotFoundError:  # a parent that is a module, not a package
            spec = None
        if spec is None:
            continue
        thing = importlib.import_module(".".join(parts[:end]))
        for attribute in parts[end:]:
            if not hasattr(thing, attribute):
                return False
            thing = getattr(thing, attribute)
        return True
    return False


def prose(path: Path) -> list[tuple[int, str]]:
    """The docstrings and comments of a Python file, each with its first line number."""
    source = path.read_text()
    found = [(token.start[0], token.string) for token in tokenize.generate_tokens(io.StringIO(source).readline)
             if token.type == tokenize.COMMENT]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                found.append((body[0].lineno, body[0].value.value))
    return found


def test_the_oracle_of_dotted_names_tells_a_moved_module_from_a_present_one(tmp_path):
    assert resolves("mapper_pbt.world.state.WorldState") and resolves("mapper_pbt.results.read")
    assert not resolves("mapper_pbt.state.WorldState")  # where it was before the layer folders
    assert not resolves("mapper_pbt.world.state.NoSuchThing")
    sample = 'def f():\n    """Uses :class:`~mapper_pbt.member.Member`."""\n    return 1  # see mapper_pbt.lock\n'
    path = tmp_path / "prose_sample.py"
    path.write_text(sample)
    names = [name for _, text in prose(path) for name in DOTTED.findall(text)]
    assert sorted(names) == ["mapper_pbt.lock", "mapper_pbt.member.Member"]


def test_docstrings_and_comments_name_only_modules_and_names_that_exist():
    """Every ``mapper_pbt.<dotted name>`` written in a docstring or a comment of the package, the analysis scripts, the
    jobs and the tests imports (a module) or is an attribute of one, so a move cannot leave stale pointers."""
    files = [path for folder in ("mapper_pbt", "analysis", "docs/experiments", "jobs", "tests", "infra")
             for path in sorted((ROOT / folder).rglob("*.py"))]
    assert len(files) > 50
    stale = [f"{path.relative_to(ROOT)}:{line}: {name}" for path in files for line, text in prose(path)
             for name in (n.rstrip(".") for n in DOTTED.findall(text)) if not resolves(name)]
    assert not stale, "names that do not exist (moved or renamed?):\n" + "\n".join(stale)


def test_no_module_of_the_package_imports_itself_back_through_others():
    """No import circle, lazy imports included (grimp reads every import statement, as the layers contract
    does): each grammar and each kind of file has one owner, so what imports it is never imported by it."""
    import grimp

    graph = grimp.build_graph("mapper_pbt")
    edges = {m: {i for i in graph.find_modules_directly_imported_by(m) if i.startswith("mapper_pbt.")}
             for m in graph.modules}
    order, low, stack, on_stack, circles = {}, {}, [], set(), []

    def visit(module: str) -> None:  # Tarjan's strongly connected components
        order[module] = low[module] = len(order)
        stack.append(module)
        on_stack.add(module)
        for other in edges.get(module, ()):
            if other not in order:
                visit(other)
                low[module] = min(low[module], low[other])
            elif other in on_stack:
                low[module] = min(low[module], order[other])
        if low[module] == order[module]:
            component = []
            while not component or component[-1] != module:
                component.append(stack.pop())
                on_stack.discard(component[-1])
            if len(component) > 1:
                circles.append(sorted(component))

    for module in sorted(edges):
        if module not in order:
            visit(module)
    assert len(edges) > 60
    assert not circles, f"modules that import each other: {circles}"


MAX_MODULE_LINES = 600


def test_no_module_of_the_package_is_over_600_lines():
    """A module that grows past 600 lines holds more than one noun (issue 27): split it behind the same names."""
    lengths = {str(path.relative_to(ROOT)): len(path.read_text().splitlines())
               for path in (ROOT / "mapper_pbt").rglob("*.py")}
    assert len(lengths) > 50  # the package was found
    assert {name: n for name, n in lengths.items() if n > MAX_MODULE_LINES} == {}
