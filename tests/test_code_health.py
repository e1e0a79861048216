"""Code health of the package: no function or method in ``bulletdrive/`` is longer than 80 lines (from its
``def`` line to its last line, docstring included; decorators not counted). Long functions are split into
named steps or small objects (issue 16); this test keeps it that way."""
from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "bulletdrive"
MAX_LINES = 80


def long_functions(root: Path = PACKAGE, limit: int = MAX_LINES) -> list[tuple[int, str]]:
    """(lines, "path:line name") of every function under ``root`` longer than ``limit`` lines."""
    found = []
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > limit:
                    found.append((n, f"{path.relative_to(root.parent)}:{node.lineno} {node.name}"))
    return sorted(found, reverse=True)


def test_no_function_over_80_lines() -> None:
    too_long = long_functions()
    listed = "; ".join(f"{where} ({n} lines)" for n, where in too_long)
    assert not too_long, f"functions over 80 lines: {listed}"


def test_the_measure_counts_def_to_last_line(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    body = "\n".join(f"    x{i} = {i}" for i in range(80))
    (pkg / "m.py").write_text(f'def short():\n    """Doc."""\n    return 1\n\n\ndef long():\n{body}\n')
    assert long_functions(pkg) == [(81, "pkg/m.py:6 long")]
