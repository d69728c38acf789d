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


def test_the_two_lock_files_pin_the_same_packages():
    """requirements.lock (what setup_venv.sh installs, with hashes) and pylock.toml (PEP 751, the same pins for
    tools that read the standard format) name the same packages at the same versions."""
    import re
    import tomllib
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    pins = dict(re.findall(r"^([A-Za-z0-9_.\-]+)==(\S+) \\$", (root / "requirements.lock").read_text(), re.M))
    norm = {re.sub(r"[-_.]+", "-", k).lower(): v for k, v in pins.items()}
    lock = tomllib.loads((root / "pylock.toml").read_text())
    assert {re.sub(r"[-_.]+", "-", p["name"]).lower(): p["version"] for p in lock["packages"]} == norm
    assert len(norm) > 100
