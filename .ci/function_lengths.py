"""Fail when a function outside the compiled kernels is longer than MAX_LINES.

Counts a function's body without its docstring (nested functions count in their parent
too). The compiled kernels (`fishtrack/points/_kernels*`, `fishtrack/video/_jpeg_kernels.py`)
are exempt: a kernel is one loop nest, written out for speed.

A ratchet for the functions that were already longer when the limit came in: each is listed
in `.ci/long_functions.txt` with its length then, and may shrink but not grow; once it is
split under the limit its line must go (a stale entry fails too, so the list only shrinks).
Usage: ``python .ci/function_lengths.py [PATH ...]``.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

MAX_LINES = 80
EXEMPT = ("fishtrack/points/_kernels", "fishtrack/video/_jpeg_kernels")
BASELINE = Path(__file__).with_name("long_functions.txt")


def read_baseline(path: Path = BASELINE) -> dict[tuple[str, str], int]:
    """Return ``{(file, function): lines}`` from the baseline (``file function lines`` rows)."""
    rows = {}
    for line in path.read_text(encoding="utf-8").splitlines() if path.exists() else []:
        line = line.split("#", 1)[0].strip()
        if line:
            file, name, lines = line.split()
            rows[(file, name)] = int(lines)
    return rows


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
    """Print every over-long function and stale baseline entry; return 1 if there is one."""
    roots = [Path(a) for a in argv] or [Path("fishtrack")]
    files = [f for r in roots for f in ([r] if r.is_file() else sorted(r.rglob("*.py")))]
    found = [(f, *row) for f in files if not str(f).startswith(EXEMPT) for row in long_functions(f)]
    baseline = read_baseline()
    failed = False
    for f, lines, name, lineno in found:
        allowed = baseline.pop((f.as_posix(), name), None)
        if allowed is None or lines > allowed:
            limit = MAX_LINES if allowed is None else f"{allowed}, its length in {BASELINE.name}"
            print(f"{f}:{lineno}: {name} has {lines} lines of code (at most {limit})")
            failed = True
    for file, name in baseline:
        if not argv or any(file.startswith(Path(a).as_posix()) for a in argv):
            print(f"{BASELINE.name}: {file} {name} is no longer over {MAX_LINES} lines: drop its entry")
            failed = True
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
