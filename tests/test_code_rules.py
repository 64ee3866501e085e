"""Rules of the project's own code that a reader relies on: no function over 60 lines (docstring and body), in
every package."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("dmn_runtime", "export", "eval", "bench")
MAX_LINES = 60


def functions(package: str) -> list[tuple[str, int]]:
    """A package's folder -> ('file:line name', length in lines) of every function and method in it."""
    found = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                where = f"{path.relative_to(ROOT)}:{node.lineno} {node.name}"
                found.append((where, node.end_lineno - node.lineno + 1))
    return found


@pytest.mark.skipif(not (ROOT / "dmn_runtime").is_dir(), reason="these tests are not in the project's tree")
@pytest.mark.parametrize("package", PACKAGES)
def test_no_function_is_over_60_lines(package):
    assert functions(package)
    assert [(where, lines) for where, lines in functions(package) if lines > MAX_LINES] == []
