"""Fail when a function outside the compiled kernels is longer than MAX_LINES.

Counts a function's body without its docstring (nested functions count in their parent
too). The compiled kernels (`fishtrack/points/_kernels*`) are exempt: a kernel is one loop
nest, written out for speed. Usage: ``python .ci/function_lengths.py [PATH ...]``.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

MAX_LINES = 80
EXEMPT = ("fishtrack/points/_kernels",)


def long_functions(path: Path):
    """Yield ``(lines, name, lineno)`` for each function of `path` over MAX_LINES."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant) \
                    and isinstance(body[0].value.value, str):
                body = body[1:]
            if not body:
                continue
            lines = body[-1].end_lineno - body[0].lineno + 1
            if lines > MAX_LINES:
                yield lines, node.name, node.lineno


def main(argv: list[str]) -> int:
    """Print every over-long function; return 1 if there is one."""
    roots = [Path(a) for a in argv] or [Path("fishtrack")]
    files = [f for r in roots for f in ([r] if r.is_file() else sorted(r.rglob("*.py")))]
    found = [(f, *row) for f in files if not str(f).startswith(EXEMPT) for row in long_functions(f)]
    for f, lines, name, lineno in found:
        print(f"{f}:{lineno}: {name} has {lines} lines of code (at most {MAX_LINES})")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
