"""House rules that ruff does not check (issue 11): no function in polibot_sim/ longer than 80 lines."""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "polibot_sim"
MAX_LINES = 80


def test_no_function_is_longer_than_80_lines():
    """From the ``def`` line to the last line of the body, docstring and comments included."""
    long = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_LINES:
                    long.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno} {node.name} ({n} lines)")
    assert not long, "functions over 80 lines: " + "; ".join(long)
